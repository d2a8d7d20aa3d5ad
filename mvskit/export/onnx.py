"""Export of an assembled network to ONNX.

:func:`export_onnx` traces :class:`~mvskit.export.graph.ExportableNetwork` with
``torch.export`` (the dynamo-based exporter, ``torch.onnx.export(..., dynamo=True)``),
height and width dynamic as multiples of the network's ``size_multiple``, batch size and
view count fixed at export; it decomposes ``torch.inverse`` into the closed-form
:func:`~mvskit.export.graph.small_inverse`, writes the ONNX file atomically with the
model card, config and signature in its metadata, and checks the file with onnxruntime
against PyTorch on the example input. Why the dynamo exporter and what does not export:
``docs/deploy.md``.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mvskit.export.graph import (
    INPUTS,
    ExportableNetwork,
    ExportRewrites,
    describe_outputs,
    output_names,
)
from mvskit.kernel.config import dump_config
from mvskit.kernel.records import MVSBatch
from mvskit.network import CascadeMVSNet
from mvskit.network.checkpoint import CheckpointError, build_card, command_line
from mvskit.utils.atomic import atomic_path

#: ONNX opset of exported graphs (``GridSample`` needs 16; 18 is the dynamo exporter's).
DEFAULT_OPSET = 18
#: Largest image side the dynamic dimensions admit (in multiples of ``size_multiple``).
MAX_SIDE = 8192
#: Relative depth tolerance of the check after writing.
CHECK_RTOL = 1e-4
#: A dynamic graph is refused where fewer than this fraction of its depths at a second
#: size are within CHECK_RTOL: a graph that does not follow the size gets most depths
#: wrong, while float rounding flips only the winner-take-all near-ties of random weights
#: (a few percent of the example input's random images).
SIZE_CHECK_FRACTION = 0.5
#: Metadata keys of an exported model.
METADATA_KEYS = ("mvskit.signature", "mvskit.config", "mvskit.card")


class ExportError(ValueError):
    """A network cannot be exported as asked (a file that is not an mvskit ONNX model is
    a :class:`~mvskit.network.checkpoint.CheckpointError`)."""


@dataclass(frozen=True)
class ExportReport:
    """What :func:`export_onnx` wrote and how closely the file reproduces PyTorch.

    Attributes:
        path: the ONNX file.
        opset: its opset.
        views: the view count it takes (fixed at export).
        size_multiple: heights and widths must be multiples of this.
        example_size: ``(H, W)`` of the example input the check ran on.
        max_abs_depth_error: the largest ``|depth_onnx - depth_torch|`` on that input.
        depth_equal_fraction: the fraction of depths that are exactly equal.
        depth_close_fraction: the fraction within :data:`CHECK_RTOL` relative.
        bytes: the file size.
    """

    path: Path
    opset: int
    views: int
    size_multiple: int
    example_size: tuple[int, int]
    max_abs_depth_error: float
    depth_equal_fraction: float
    depth_close_fraction: float
    bytes: int


def example_inputs(
    network: CascadeMVSNet, views: int, size: tuple[int, int] | None = None, seed: int = 0
) -> tuple[torch.Tensor, ...]:
    """A geometrically sensible input (sources orbiting a point 600 units ahead, depth
    range [400, 900]) of ``size`` (default ``2 m x 3 m``, ``m`` the size multiple: the
    trace must not see a map of size 1 at any stage, which it would treat as a constant)."""
    m = network.size_multiple
    H, W = size or (2 * m, 3 * m)
    gen = torch.Generator().manual_seed(seed)
    K = torch.tensor([[0.8 * W, 0.0, (W - 1) / 2], [0.0, 0.8 * W, (H - 1) / 2], [0.0, 0.0, 1.0]])
    poses = []
    for v in range(views):
        angle = torch.tensor(0.06 * v * (1 if v % 2 else -1))
        c, s = torch.cos(angle), torch.sin(angle)
        R = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        centre = torch.tensor([0.0, 0.0, 600.0])
        E = torch.eye(4)
        E[:3, :3] = R
        E[:3, 3] = centre - R @ centre  # rotate about the point 600 ahead
        poses.append(E)
    return (
        torch.rand(1, views, 3, H, W, generator=gen),
        K.expand(1, views, 3, 3).clone(),
        torch.stack(poses)[None],
        torch.tensor([[400.0, 900.0]]),
    )


def export_onnx(
    network: CascadeMVSNet,
    out: str | Path,
    *,
    views: int = 5,
    opset: int = DEFAULT_OPSET,
    example_size: tuple[int, int] | None = None,
    dynamic: bool = True,
    card: Mapping[str, Any] | None = None,
) -> ExportReport:
    """Exports ``network`` (moved to CPU, eval mode) to the ONNX file ``out``.

    Args:
        views: views per sample (reference included) the model takes; fixed at export.
        opset: ONNX opset, at least 16 (``GridSample``).
        example_size: ``(H, W)`` of the traced example, multiples of the size multiple
            (default ``2 m x 3 m``).
        dynamic: height and width dynamic (any multiple of the size multiple); ``False``:
            a graph of the example size only. A dynamic graph is checked at a second size
            too; where it does not reproduce PyTorch there (a component computes sizes with
            Python numbers, as GeoMVSNet's frequency filter does), the export is refused
            with a message that says to export a static one.
        card: the checkpoint's model card, stored in the file's metadata with
            ``origin.exported`` added.

    Returns:
        :class:`ExportReport`, including how closely onnxruntime reproduces PyTorch's
        depths on the example input.
    """
    if opset < 16:
        raise ExportError(f"opset {opset}: the plane sweep's GridSample needs opset 16 or later")
    if views < 2:
        raise ExportError(f"views {views}: a sample needs the reference and at least one source")
    network = network.cpu().eval()
    m = network.size_multiple
    if example_size is not None and (example_size[0] % m or example_size[1] % m):
        raise ExportError(
            f"example size {example_size[0]}x{example_size[1]} is not a multiple of {m}, the "
            f"network's size multiple"
        )
    inputs = example_inputs(network, views, example_size)
    graph = ExportableNetwork(network).eval()
    names = output_names(network.strides)
    h = torch.export.Dim("h", min=1, max=MAX_SIDE // m)
    w = torch.export.Dim("w", min=1, max=MAX_SIDE // m)
    shapes = {
        "images": {3: m * h, 4: m * w} if dynamic else None,
        "intrinsics": None,
        "cam_from_world": None,
        "depth_range": None,
    }
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            with ExportRewrites():
                program = torch.export.export(graph, inputs, dynamic_shapes=shapes, strict=False)
            onnx_program = torch.onnx.export(
                program,
                inputs,
                dynamo=True,
                opset_version=opset,
                input_names=list(INPUTS),
                output_names=names,
                optimize=False,  # onnxruntime optimises the graph when it loads it
                verbose=False,
            )
        except Exception as exc:
            raise ExportError(
                f"{network.config.name or 'the network'} does not export to ONNX: "
                f"{type(exc).__name__}: {_first_line(exc)}"
            ) from exc
    assert onnx_program is not None
    model = onnx_program.model_proto
    signature = {
        "inputs": {
            "images": f"(1, {views}, 3, H, W) float32 RGB in [0, 1]; view 0 is the reference",
            "intrinsics": f"(1, {views}, 3, 3) float32 pixel intrinsics at the image resolution",
            "cam_from_world": f"(1, {views}, 4, 4) float32 world-to-camera (OpenCV axes)",
            "depth_range": "(1, 2) float32 [near, far] of the reference view",
        },
        "outputs": describe_outputs(network),
        "batch": 1,
        "views": views,
        "size_multiple": m,
        "max_side": MAX_SIDE,
        "static_size": None if dynamic else list(inputs[0].shape[-2:]),
        "num_stages": network.num_stages,
        "strides": network.strides,
        "opset": opset,
    }
    config = dump_config(network.config)
    story: dict[str, Any] = {
        k: card[k] for k in ("origin", "training", "validation") if card and k in card
    }
    story["command"] = (card or {}).get("command")
    full_card = build_card(config, network.state_dict(), story)
    full_card["origin"]["exported"] = {
        "format": "onnx",
        "opset": opset,
        "views": views,
        "command": command_line(),
        "torch": str(torch.__version__),
    }
    for key, value in (
        ("mvskit.signature", signature),
        ("mvskit.config", config),
        ("mvskit.card", full_card),
    ):
        entry = model.metadata_props.add()
        entry.key, entry.value = key, json.dumps(value)
    model.producer_name = "mvskit"
    out = Path(out)
    # lazy: onnx is needed only to export
    import onnx

    with atomic_path(out) as tmp:
        onnx.save_model(model, str(tmp))
        max_err, equal, close = _check(tmp, network, inputs)
        if dynamic:
            H, W = (int(n) for n in inputs[0].shape[-2:])
            other = (W, H) if W != H else (H + m, W)
            second = example_inputs(network, views, other, seed=1)
            try:
                _, _, close_other = _check(tmp, network, second)
                problem = f"{100 * close_other:.1f} % of the depths within {CHECK_RTOL:g} relative"
            except Exception as exc:  # onnxruntime refuses the shapes: sizes baked in
                close_other, problem = 0.0, f"onnxruntime: {_first_line(exc)}"
            if close_other < SIZE_CHECK_FRACTION:
                raise ExportError(
                    f"the graph traced at {H}x{W} does not reproduce PyTorch at "
                    f"{other[0]}x{other[1]} ({problem}): a component computes sizes with "
                    f"Python numbers, which a dynamic graph cannot follow; export a graph of "
                    f"one size (--static, dynamic=False)"
                )
    return ExportReport(
        path=out,
        opset=opset,
        views=views,
        size_multiple=m,
        example_size=(int(inputs[0].shape[-2]), int(inputs[0].shape[-1])),
        max_abs_depth_error=max_err,
        depth_equal_fraction=equal,
        depth_close_fraction=close,
        bytes=out.stat().st_size,
    )


def _first_line(exc: BaseException) -> str:
    lines = [line for line in str(exc).splitlines() if line.strip()]
    summary = [line for line in lines if "Exception summary" not in line]
    return summary[0] if summary else type(exc).__name__


def _check(
    path: Path, network: CascadeMVSNet, inputs: tuple[torch.Tensor, ...]
) -> tuple[float, float, float]:
    """Runs the file with onnxruntime on ``inputs`` and the network with PyTorch:
    ``(max |depth difference|, fraction of depths equal, fraction within CHECK_RTOL)``."""
    # lazy: onnxruntime is needed only to run exported models
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.log_severity_level = 4  # fatal only: a refused shape is reported by the caller
    session = ort.InferenceSession(
        str(path), sess_options=options, providers=["CPUExecutionProvider"]
    )
    feed = {name: t.numpy() for name, t in zip(INPUTS, inputs)}
    depth = session.run(["depth"], feed)[0]
    with torch.inference_mode():
        images, K, E, depth_range = inputs
        ref = network(MVSBatch(images, K, E, depth_range)).depth.numpy()
    diff = np.abs(depth - ref)
    close = diff <= CHECK_RTOL * np.abs(ref)
    return float(diff.max()), float((diff == 0).mean()), float(close.mean())


def read_onnx_metadata(path: str | Path) -> dict[str, Any]:
    """The mvskit metadata of an exported model: ``signature``, ``config``, ``card``."""
    # lazy: onnx is needed only for exported models
    import onnx

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such ONNX file")
    try:
        model = onnx.load_model(str(path), load_external_data=False)
    except Exception as exc:
        raise CheckpointError(f"{path} is not an ONNX model: {type(exc).__name__}: {exc}") from None
    props = {p.key: p.value for p in model.metadata_props}
    missing = [k for k in METADATA_KEYS if k not in props]
    if missing:
        raise CheckpointError(
            f"{path} is an ONNX model but not one exported by mvskit (no {', '.join(missing)} "
            f"metadata); export one with `mvskit export CHECKPOINT --format onnx OUT.onnx`"
        )
    return {k.removeprefix("mvskit."): json.loads(props[k]) for k in METADATA_KEYS}


def read_onnx_card(path: str | Path) -> dict[str, Any]:
    """The model card stored in an exported model."""
    return dict(read_onnx_metadata(path)["card"])
