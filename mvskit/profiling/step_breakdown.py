"""Where a training step's time goes: each part's forward and its backward.

The forward of :class:`~mvskit.network.CascadeMVSNet` runs every part inside a
``torch.profiler.record_function`` scope (``features``, ``stage<s>.sample``, ``.warp``,
``.aggregate``, ``.regularize``, ``.head``) and the trainer computes the loss inside
``loss``. :func:`profile_step` runs whole steps under ``torch.profiler`` and charges

- to a part's **forward** the time inside its scope (a scope nested in another, such as
  the warps of an aggregator that takes its sources one at a time, counts for itself and
  not for the enclosing one);
- to a part's **backward** the time of every autograd node that an operator of its
  forward created: the profiler gives each forward operator and the node that
  differentiates it the same sequence number, so a node's time goes to the scope its
  operator ran in, wherever the engine runs it;
- to ``optimizer`` the optimiser's ``zero_grad`` and ``step``;
- to ``other backward`` the nodes tied to no scope: the accumulation of leaf gradients
  (``AccumulateGrad``), nodes of operators outside every scope, and nodes whose sequence
  number the profiler does not tie to a forward operator (``CopySlices``, made by
  in-place writes into views).

The step's remaining profiled time (Python glue, bookkeeping) is ``other``. Across the
parts, ``convolution_s`` is the own time of the convolution kernels (forward and
backward, 2-D and 3-D, plain and transposed: the profiler's self time of every
``aten::`` operator named for a convolution), the share of the step that a change of op
structure cannot take off where both structures run the same convolutions
(:func:`format_convolution_bound`). The
profiler adds its own overhead per operator, so the profiled step is slower than an
unprofiled one: read the shares, and time steps without the profiler
(``benchmarks/bench_train.py``) for speed.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from torch.profiler import ProfilerActivity, profile, record_function

from mvskit.profiling.breakdown import _table

#: the scopes a step's time is charged to
_SCOPE = re.compile(r"^(features|loss|stage\d+\.(sample|warp|aggregate|regularize|head))$")
_NODE = "autograd::engine::evaluate_function: "
_ACCUMULATE = "torch::autograd::AccumulateGrad"
_OPTIMIZER = re.compile(r"^Optimizer\.(step|zero_grad)#")
#: the convolution operators: conv2d, _convolution, mkldnn_convolution,
#: convolution_backward, _slow_conv2d_forward, slow_conv_transpose3d, _conv_depthwise2d, ...
_CONVOLUTION = re.compile(r"^aten::\w*(conv\dd|convolution|conv_transpose|conv_depthwise)")
#: the name of the scope around each profiled step
STEP_SCOPE = "training_step"
#: the parts of a stage, in the order they run
STAGE_PARTS = ("sample", "warp", "aggregate", "regularize", "head")


@dataclass
class StepBreakdown:
    """Seconds per training step (mean over the profiled steps).

    Attributes:
        forward: scope -> seconds of its forward (nested scopes excluded).
        backward: scope -> seconds of the autograd nodes its forward's operators created.
        other_backward_s: the autograd nodes tied to no scope (leaf-gradient
            accumulation, ``CopySlices``, nodes of operators outside every scope).
        optimizer_s: the optimiser's ``zero_grad`` and ``step``.
        total_s: the whole profiled step.
        backward_ops: ``(autograd node, seconds, calls per step)``, largest first.
        convolution_s: the own time of the convolution kernels, forward and backward.
        operator_s: ``aten::`` operator -> its own (self) seconds, over the whole step.
    """

    forward: dict[str, float] = field(default_factory=dict)
    backward: dict[str, float] = field(default_factory=dict)
    other_backward_s: float = 0.0
    optimizer_s: float = 0.0
    total_s: float = 0.0
    backward_ops: list[tuple[str, float, float]] = field(default_factory=list)
    convolution_s: float = 0.0
    operator_s: dict[str, float] = field(default_factory=dict)

    @property
    def other_s(self) -> float:
        """The step's time charged to nothing above (Python glue, bookkeeping)."""
        charged = sum(self.forward.values()) + sum(self.backward.values())
        return self.total_s - charged - self.other_backward_s - self.optimizer_s

    def part(self, name: str) -> tuple[float, float]:
        """``(forward, backward)`` seconds of ``features``, ``loss`` or a stage part
        (``warp``: summed over the stages)."""
        if name in ("features", "loss"):
            return self.forward.get(name, 0.0), self.backward.get(name, 0.0)
        keys = [k for k in set(self.forward) | set(self.backward) if k.endswith(f".{name}")]
        return (
            sum(self.forward.get(k, 0.0) for k in keys),
            sum(self.backward.get(k, 0.0) for k in keys),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "forward": self.forward,
            "backward": self.backward,
            "other_backward_s": self.other_backward_s,
            "optimizer_s": self.optimizer_s,
            "total_s": self.total_s,
            "backward_ops": [list(op) for op in self.backward_ops],
            "convolution_s": self.convolution_s,
            "operator_s": self.operator_s,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StepBreakdown:
        return cls(
            forward={str(k): float(v) for k, v in data["forward"].items()},
            backward={str(k): float(v) for k, v in data["backward"].items()},
            other_backward_s=float(data["other_backward_s"]),
            optimizer_s=float(data["optimizer_s"]),
            total_s=float(data["total_s"]),
            backward_ops=[(str(n), float(s), float(c)) for n, s, c in data["backward_ops"]],
            convolution_s=float(data.get("convolution_s", 0.0)),
            operator_s={str(k): float(v) for k, v in data.get("operator_s", {}).items()},
        )


def _scope_of(event: Any) -> str | None:
    """The innermost scope around ``event`` (itself included), or ``None``."""
    while event is not None:
        if _SCOPE.match(event.name):
            return str(event.name)
        event = event.cpu_parent
    return None


def _inside_node(event: Any) -> bool:
    parent = event.cpu_parent
    while parent is not None:
        if parent.name.startswith(_NODE):
            return True
        parent = parent.cpu_parent
    return False


def _nested_scope_time(event: Any) -> float:
    """Microseconds of the outermost scopes below ``event``."""
    total = 0.0
    for child in event.cpu_children:
        if _SCOPE.match(child.name):
            total += float(child.cpu_time_total)
        else:
            total += _nested_scope_time(child)
    return total


def profile_step(step: Callable[[], object], *, repeats: int = 1) -> StepBreakdown:
    """Profiles ``repeats`` calls of ``step`` (one whole training step each: zero_grad,
    forward, loss, backward, optimiser step) on the CPU, after one unprofiled warm-up
    call."""
    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats}")
    step()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(repeats):
            with record_function(STEP_SCOPE):
                step()
    events = list(prof.events())
    # forward operators -> the scope they ran in, by sequence number (per thread)
    scope_of_op: dict[tuple[int, int], str] = {}
    out = StepBreakdown()
    nodes: dict[str, list[float]] = {}
    us = 1e6 * repeats
    top_nodes = []  # the engine's evaluations of autograd nodes, outermost only
    for e in events:
        if e.name.startswith("aten::"):
            own = float(e.self_cpu_time_total) / us
            out.operator_s[e.name] = out.operator_s.get(e.name, 0.0) + own
            if _CONVOLUTION.match(e.name):
                out.convolution_s += own
        if _inside_node(e):
            continue
        if e.name.startswith(_NODE):
            top_nodes.append(e)
            continue
        if e.sequence_nr >= 0:
            scope = _scope_of(e)
            if scope is not None:
                scope_of_op[(e.thread, e.sequence_nr)] = scope
        if _SCOPE.match(e.name):
            own = float(e.cpu_time_total) - _nested_scope_time(e)
            out.forward[e.name] = out.forward.get(e.name, 0.0) + own / us
        elif _OPTIMIZER.match(e.name):
            out.optimizer_s += float(e.cpu_time_total) / us
        elif e.name == STEP_SCOPE:
            out.total_s += float(e.cpu_time_total) / us
    for e in top_nodes:
        seconds = float(e.cpu_time_total) / us
        node = e.name[len(_NODE) :]
        stat = nodes.setdefault(node, [0.0, 0.0])
        stat[0] += seconds
        stat[1] += 1 / repeats
        scope = scope_of_op.get((e.fwd_thread, e.sequence_nr)) if node != _ACCUMULATE else None
        if scope is None:
            out.other_backward_s += seconds
        else:
            out.backward[scope] = out.backward.get(scope, 0.0) + seconds
    out.backward_ops = sorted(((n, s, c) for n, (s, c) in nodes.items()), key=lambda x: -x[1])
    return out


def mean_breakdown(breakdowns: list[StepBreakdown]) -> StepBreakdown:
    """The mean of several breakdowns of the same step (each part's mean seconds)."""
    if not breakdowns:
        raise ValueError("mean_breakdown needs at least one breakdown")
    n = len(breakdowns)

    def mean_of(attr: str) -> dict[str, float]:
        keys = sorted({k for b in breakdowns for k in getattr(b, attr)})
        return {k: sum(getattr(b, attr).get(k, 0.0) for b in breakdowns) / n for k in keys}

    ops: dict[str, list[float]] = {}
    for b in breakdowns:
        for name, sec, calls in b.backward_ops:
            stat = ops.setdefault(name, [0.0, 0.0])
            stat[0] += sec / n
            stat[1] += calls / n
    return StepBreakdown(
        forward=mean_of("forward"),
        backward=mean_of("backward"),
        other_backward_s=sum(b.other_backward_s for b in breakdowns) / n,
        optimizer_s=sum(b.optimizer_s for b in breakdowns) / n,
        total_s=sum(b.total_s for b in breakdowns) / n,
        backward_ops=sorted(((k, s, c) for k, (s, c) in ops.items()), key=lambda x: -x[1]),
        convolution_s=sum(b.convolution_s for b in breakdowns) / n,
        operator_s=mean_of("operator_s"),
    )


def _lumps(b: StepBreakdown) -> dict[str, float]:
    """The step's time outside the parts, by the row names the tables print."""
    return {"other backward": b.other_backward_s, "optimizer": b.optimizer_s, "other": b.other_s}


def _stages(b: StepBreakdown) -> list[int]:
    keys = set(b.forward) | set(b.backward)
    return sorted({int(k.split(".")[0][5:]) for k in keys if k.startswith("stage")})


def format_step_breakdown(b: StepBreakdown, *, top_ops: int = 12) -> str:
    """Two tables: forward, backward and share per part (with each stage's forward plus
    backward); the costliest autograd nodes."""
    stages = _stages(b)
    total = b.total_s or 1.0
    head = ["part", "forward", "backward", "both", "share", *(f"stage {s + 1}" for s in stages)]
    rows = []
    for name in ("features", *STAGE_PARTS, "loss"):
        fwd, bwd = b.part(name)
        per_stage = [
            b.forward.get(f"stage{s}.{name}", 0.0) + b.backward.get(f"stage{s}.{name}", 0.0)
            for s in stages
        ]
        cells = [f"{v:.3f}" for v in per_stage] if name in STAGE_PARTS else ["" for _ in stages]
        share = f"{(fwd + bwd) / total:.0%}"
        rows.append([name, f"{fwd:.3f}", f"{bwd:.3f}", f"{fwd + bwd:.3f}", share, *cells])
    for name, value in _lumps(b).items():
        rows.append([name, "", "", f"{value:.3f}", f"{value / total:.0%}", *("" for _ in stages)])
    lines = [f"time per training step by part, seconds (cpu; profiled step {b.total_s:.3f} s)"]
    lines += _table(head, rows)
    lines.append(
        f"convolution kernels (forward and backward, in every part): {b.convolution_s:.3f} s, "
        f"{b.convolution_s / total:.0%}"
    )
    lines.append("")
    lines.append("costliest autograd nodes (backward)")
    op_rows = [
        [name, f"{sec:.3f}", f"{sec / total:.0%}", f"{calls:g}"]
        for name, sec, calls in b.backward_ops[:top_ops]
    ]
    lines += _table(["node", "seconds", "share", "calls"], op_rows)
    return "\n".join(lines)


def format_step_comparison(breakdowns: dict[str, StepBreakdown], reference: str) -> str:
    """One table: each part's forward and backward seconds per row of ``breakdowns``,
    and each row's part time over the ``reference`` row's."""
    if reference not in breakdowns:
        raise ValueError(f"no breakdown labelled {reference!r} among {sorted(breakdowns)}")
    ref = breakdowns[reference]
    labels = [reference, *(k for k in breakdowns if k != reference)]
    head = ["part"]
    for label in labels:
        head += [f"{label} fwd", f"{label} bwd"]
    head += [f"{label} /{reference}" for label in labels[1:]]

    def both(b: StepBreakdown, name: str) -> float:
        lumps = _lumps(b)
        return lumps[name] if name in lumps else sum(b.part(name))

    lump_names = tuple(_lumps(ref))
    rows = []
    for name in ("features", *STAGE_PARTS, "loss", *lump_names):
        row = [name]
        for label in labels:
            if name in lump_names:
                row += ["", f"{both(breakdowns[label], name):.3f}"]
            else:
                fwd, bwd = breakdowns[label].part(name)
                row += [f"{fwd:.3f}", f"{bwd:.3f}"]
        base = both(ref, name)
        row += [
            f"{both(breakdowns[label], name) / base:.2f}" if base > 0 else ""
            for label in labels[1:]
        ]
        rows.append(row)
    step = ["step (profiled)"]
    for label in labels:
        step += ["", f"{breakdowns[label].total_s:.3f}"]
    step += [f"{breakdowns[label].total_s / ref.total_s:.2f}" for label in labels[1:]]
    rows.append(step)
    lines = ["time per training step by part, seconds (cpu, profiled)"]
    lines += _table(head, rows)
    return "\n".join(lines)


def format_convolution_bound(
    breakdowns: dict[str, StepBreakdown], reference: str, *, target: float = 1.5, top_ops: int = 10
) -> str:
    """Per row of ``breakdowns``, its convolution kernels' seconds and the rest of its
    step; per row besides ``reference``, the ``reference`` row's step over that row's
    convolutions alone: the most its samples/s could be the reference's if every other
    operator of its step took no time at all (an upper bound for rows that run the same
    convolutions as the reference), and what the rest of its step would have to fall to
    for the samples/s ratio ``target``; then the ``top_ops`` costliest other operators
    (own seconds) of the rows side by side."""
    if reference not in breakdowns:
        raise ValueError(f"no breakdown labelled {reference!r} among {sorted(breakdowns)}")
    ref = breakdowns[reference]
    labels = [reference, *(k for k in breakdowns if k != reference)]
    rows = [
        [
            label,
            f"{b.convolution_s:.3f}",
            f"{b.total_s - b.convolution_s:.3f}",
            f"{b.total_s:.3f}",
            f"{b.convolution_s / b.total_s:.0%}" if b.total_s > 0 else "",
        ]
        for label, b in ((k, breakdowns[k]) for k in labels)
    ]
    lines = ["convolution kernels and the rest of each step, seconds (cpu, profiled)"]
    lines += _table(["row", "convolutions", "rest", "step", "share"], rows)
    for label in labels[1:]:
        b = breakdowns[label]
        if b.convolution_s <= 0:
            lines.append(f"{label}: no convolution kernels in the profiled step")
            continue
        bound = ref.total_s / b.convolution_s
        rest_at = ref.total_s / target - b.convolution_s
        need = (
            f"{rest_at:.3f} s ({rest_at / (b.total_s - b.convolution_s):.0%} of its rest now)"
            if rest_at > 0
            else "below zero: its convolutions alone take longer"
        )
        lines.append(
            f"{label}: {reference}'s step over {label}'s convolutions = {bound:.2f}x, "
            f"the most its samples/s could be {reference}'s with everything else free; "
            f"for {target:g}x, its rest would have to fall to {need}"
        )
    other: dict[str, float] = {}
    for b in breakdowns.values():
        for name, sec in b.operator_s.items():
            if not _CONVOLUTION.match(name):
                other[name] = max(other.get(name, 0.0), sec)
    names = sorted(other, key=lambda k: -other[k])[:top_ops]
    if names:
        lines.append("")
        lines.append("the costliest other operators, own seconds per profiled step")
        op_rows = [
            [name, *(f"{breakdowns[k].operator_s.get(name, 0.0):.3f}" for k in labels)]
            for name in names
        ]
        lines += _table(["operator", *labels], op_rows)
    return "\n".join(lines)


__all__ = [
    "STAGE_PARTS",
    "STEP_SCOPE",
    "StepBreakdown",
    "format_convolution_bound",
    "format_step_breakdown",
    "format_step_comparison",
    "mean_breakdown",
    "profile_step",
]
