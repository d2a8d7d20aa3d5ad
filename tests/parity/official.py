"""Adapters from the official cascade implementations' tensor layouts to mvskit records,
and the comparison rules of the fixtures' READMEs."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from torch import Tensor

from mvskit import MVSBatch
from mvskit.kernel.records import StageOutput


def stage_keys(proj_matrices: dict[str, Tensor]) -> list[str]:
    """``stage1 .. stageS`` in order."""
    return sorted(proj_matrices, key=lambda k: int(k.removeprefix("stage")))


def batch_from_official(inputs: dict) -> MVSBatch:
    """``imgs`` (B, V, 3, H, W), ``proj_matrices[stageS]`` (B, V, 2, 4, 4) with the
    full-resolution intrinsics in slot 1, ``depth_values`` (B, N) -> :class:`MVSBatch`.
    Only the first and last depth values matter to the official models."""
    keys = stage_keys(inputs["proj_matrices"])
    finest = inputs["proj_matrices"][keys[-1]]
    return MVSBatch(
        images=inputs["imgs"],
        intrinsics=finest[:, :, 1, :3, :3].clone(),
        cam_from_world=finest[:, :, 0].clone(),
        depth_range=inputs["depth_values"][:, [0, -1]].clone(),
    )


@dataclass(frozen=True)
class Tolerance:
    atol: float
    rtol: float

    def failing(self, mine: Tensor, ref: Tensor) -> Tensor:
        return (mine.double() - ref.double()).abs() > self.atol + self.rtol * ref.double().abs()


#: The comparison table of ``icg_mvsnet/README.md``, used where a README has no table.
DEFAULT_TOLERANCES = {
    "depth": Tolerance(1e-3, 1e-5),
    "hypo_depth": Tolerance(1e-3, 1e-5),
    "inverse_min_depth": Tolerance(1e-9, 1e-5),
    "inverse_max_depth": Tolerance(1e-9, 1e-5),
    "attn_weight": Tolerance(1e-6, 1e-5),
    "photometric_confidence": Tolerance(1e-6, 1e-5),
    "coarse_cost": Tolerance(1e-7, 1e-4),
}

_ROW = re.compile(r"^\|\s*((?:`[a-z_]+`[ ,]*)+)\|\s*([0-9.eE+-]+)\s*\|\s*([0-9.eE+-]+)\s*\|")


def readme_tolerances(folder: Path) -> dict[str, Tolerance]:
    """The ``| keys | atol | rtol |`` rows of the fixture's README, over the defaults."""
    table = dict(DEFAULT_TOLERANCES)
    readme = folder / "README.md"
    if readme.is_file():
        for line in readme.read_text(encoding="utf-8").splitlines():
            m = _ROW.match(line.strip())
            if m:
                tol = Tolerance(float(m[2]), float(m[3]))
                for key in re.findall(r"`([a-z_]+)`", m[1]):
                    table[key] = tol
    return table


def near_tie(prob: Tensor, margin: float) -> Tensor:
    """Pixels :math:`(B, h, w)` whose top-1 and top-2 probabilities differ by < margin."""
    top = prob.topk(2, dim=1).values
    return (top[:, 0] - top[:, 1]) < margin


BUFFER_SUFFIXES = ("running_mean", "running_var", "num_batches_tracked")


def parameter_count(state: dict[str, Tensor], drop_prefixes: tuple[str, ...] = ()) -> int:
    """Parameters of an official state dict: every entry but BatchNorm buffers (and keys
    under ``drop_prefixes``)."""
    return sum(
        v.numel()
        for k, v in state.items()
        if not k.endswith(BUFFER_SUFFIXES) and not k.startswith(drop_prefixes)
    )


def teacher_output(
    outputs: dict, keys: list[str], s: int, cost_key: str | None = None
) -> StageOutput | None:
    """Stage ``s - 1``'s official outputs as the ``previous`` an mvskit stage sees (``None``
    at the first stage). ``cost_key`` names the shared cost volume, if the model has one."""
    if s == 0:
        return None
    ref = outputs[keys[s - 1]]
    prob = ref["attn_weight"]
    return StageOutput(
        depth=ref["depth"],
        confidence=prob.max(1).values,
        prob=prob,
        hypotheses=ref["hypo_depth"],
        cost=ref[cost_key] if cost_key is not None else None,
    )
