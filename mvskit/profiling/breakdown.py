"""Where a forward's time goes: per stage and part, and per operator.

:class:`~mvskit.network.CascadeMVSNet` runs every part of its forward inside a
``torch.profiler.record_function`` scope (``features``, ``stage<s>.sample``, ``.warp``,
``.aggregate``, ``.regularize``, ``.head``). :func:`profile_forward` runs forwards under
``torch.profiler`` and sums the time of each scope and of each operator.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import torch
from torch.profiler import ProfilerActivity, profile

from mvskit.kernel.records import MVSBatch

#: the scope names the network records
_SCOPE = re.compile(r"^(features|stage\d+\.(sample|warp|aggregate|regularize|head))$")
PARTS = ("sample", "warp", "aggregate", "regularize", "head")


@dataclass
class Breakdown:
    """Seconds per forward (mean over the profiled forwards).

    Attributes:
        scopes: scope name -> wall seconds inside it (children included, but for the
            warps of sources an aggregator takes one at a time, which count as ``warp``).
        ops: ``(operator, self seconds, calls per forward)``, largest first.
        total_s: wall seconds of the whole forward.
        device: ``"cpu"`` or ``"cuda"``: for CUDA, the times are the kernels' device time.
    """

    scopes: dict[str, float] = field(default_factory=dict)
    ops: list[tuple[str, float, float]] = field(default_factory=list)
    total_s: float = 0.0
    device: str = "cpu"

    def to_dict(self) -> dict[str, Any]:
        return {
            "scopes": self.scopes,
            "ops": [list(op) for op in self.ops],
            "total_s": self.total_s,
            "device": self.device,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Breakdown:
        return cls(
            scopes=dict(data["scopes"]),
            ops=[(str(n), float(s), float(c)) for n, s, c in data["ops"]],
            total_s=float(data["total_s"]),
            device=str(data.get("device", "cpu")),
        )


def profile_forward(network: torch.nn.Module, batch: MVSBatch, *, repeats: int = 1) -> Breakdown:
    """Profiles ``repeats`` forwards of ``network`` (eval mode, inference mode) on ``batch``
    after one unprofiled warm-up forward."""
    network.eval()
    cuda = batch.images.device.type == "cuda"
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])
    with torch.inference_mode():
        network(batch)
        with profile(activities=activities) as prof:
            for _ in range(repeats):
                network(batch)
            if cuda:
                torch.cuda.synchronize()
    scopes: dict[str, float] = {}
    ops: list[tuple[str, float, float]] = []
    for event in prof.key_averages():
        if cuda:
            total_us = float(getattr(event, "device_time_total", 0.0))
            self_us = float(getattr(event, "self_device_time_total", 0.0))
        else:
            total_us = float(event.cpu_time_total)
            self_us = float(event.self_cpu_time_total)
        if _SCOPE.match(event.key):
            scopes[event.key] = total_us / 1e6 / repeats
        elif self_us > 0 and not event.key.startswith("ProfilerStep"):
            ops.append((event.key, self_us / 1e6 / repeats, event.count / repeats))
    # an aggregator that takes its sources one at a time warps them inside its own scope:
    # that time is the warp's, not the aggregation's
    time_of = "device_time_total" if cuda else "cpu_time_total"
    for event in prof.events():
        if _SCOPE.match(event.name) and event.name.endswith(".aggregate"):
            inner = sum(
                float(getattr(child, time_of, 0.0))
                for child in event.cpu_children
                if child.name.endswith(".warp")
            )
            scopes[event.name] -= inner / 1e6 / repeats
    ops.sort(key=lambda op: -op[1])
    total = sum(scopes.values())
    return Breakdown(scopes=scopes, ops=ops, total_s=total, device="cuda" if cuda else "cpu")


def format_breakdown(b: Breakdown, *, top_ops: int = 15) -> str:
    """Two tables: seconds and share per stage and part; the costliest operators."""
    stages = sorted(
        {int(k.split(".")[0][5:]) for k in b.scopes if k.startswith("stage")},
    )
    total = b.total_s or 1.0
    head = ["part", *(f"stage {s + 1}" for s in stages), "all stages", "share"]
    rows = []
    features = b.scopes.get("features", 0.0)
    rows.append(["features", *("" for _ in stages), f"{features:.3f}", f"{features / total:.0%}"])
    for part in PARTS:
        values = [b.scopes.get(f"stage{s}.{part}", 0.0) for s in stages]
        share = sum(values) / total
        rows.append([part, *(f"{v:.3f}" for v in values), f"{sum(values):.3f}", f"{share:.0%}"])
    per_stage = [sum(b.scopes.get(f"stage{s}.{p}", 0.0) for p in PARTS) for s in stages]
    rows.append(["stage total", *(f"{v:.3f}" for v in per_stage), f"{sum(per_stage):.3f}", ""])
    lines = [f"time per forward by part, seconds ({b.device}; total {b.total_s:.3f} s)"]
    lines += _table(head, rows)
    lines.append("")
    lines.append(f"costliest operators (self time, {b.device})")
    op_rows = [
        [name, f"{sec:.3f}", f"{sec / total:.0%}", f"{calls:g}"] for name, sec, calls in b.ops
    ][:top_ops]
    lines += _table(["operator", "seconds", "share", "calls"], op_rows)
    return "\n".join(lines)


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(x) for x in col) for col in zip(head, *rows)]
    out = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    out.append("  ".join("-" * w for w in widths))
    out += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in rows]
    return out
