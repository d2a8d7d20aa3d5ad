"""Training-path operators of mvskit against torch's, side by side in one process.

    .venv/bin/python benchmarks/bench_train_ops.py --size 128x192 --views 5 --batch 2 --threads 1

For each operator that mvskit's training step computes differently from torch's own, at
the shapes one training step of the network (``--config``, default ``icg_mvsnet``)
gives it at that size, the forward plus backward time of torch's operator and of
mvskit's on the same tensors, the two alternating, the median over ``--repeats``:

- ``batchnorm``: training-mode BatchNorm of the regularizers' channels-last cost volumes
  (:func:`mvskit.nn.batchnorm.batch_norm` against ``nn.BatchNorm2d``), at the input
  shapes a forward hook records in one training forward of the network, for the shapes
  the wide view serves;
- ``upsample2x``: the feature pyramid's bilinear x2 upsampling
  (:func:`mvskit.nn.upsample.upsample2x` against ``F.interpolate``) at its three levels.

Prints per shape the calls per training step, both times in ms, mvskit's time over
torch's, and the largest relative difference of the outputs and input gradients; then per
operator the times summed over one step's calls.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time
from collections import Counter
from collections.abc import Callable, Mapping

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def _median_ms(fns: dict[str, Callable[[], None]], repeats: int) -> dict[str, float]:
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for i in range(repeats):
        for name in list(fns) if i % 2 == 0 else list(reversed(fns)):
            t = time.perf_counter()
            fns[name]()
            times[name].append(time.perf_counter() - t)
    return {k: 1e3 * statistics.median(v) for k, v in times.items()}


def _rel(a: Tensor, b: Tensor) -> float:
    a, b = a.detach(), b.detach()
    return float((a - b).abs().max() / b.abs().max().clamp_min(1e-30))


def _compare(
    apply: Mapping[str, Callable[[Tensor], Tensor]], x: Tensor, g: Tensor, repeats: int
) -> dict:
    """Forward plus backward of each of ``apply`` on its own copy of ``x`` with the output
    gradient ``g``: the median ms of each, and the largest relative difference of
    mvskit's output and input gradient from torch's."""
    ins = {k: x.clone().requires_grad_() for k in apply}

    def step(k: str) -> Callable[[], None]:
        return lambda: apply[k](ins[k]).backward(g)

    ms = _median_ms({k: step(k) for k in apply}, repeats)
    out = {k: apply[k](ins[k]) for k in apply}
    grads = {k: torch.autograd.grad(out[k], ins[k], g)[0] for k in apply}
    diff = max(_rel(out["mvskit"], out["torch"]), _rel(grads["mvskit"], grads["torch"]))
    return {**ms, "diff": diff}


def batchnorm_shapes(config: str, size: tuple[int, int], views: int, batch: int) -> Counter:
    """Input shapes (and calls per step) of the training-mode BatchNorms that the wide
    view serves, recorded in one training forward of ``config``'s network."""
    from mvskit import CascadeMVSNet, load_config
    from mvskit.nn.batchnorm import wide_groups
    from mvskit.profiling.forward import bench_batch

    net = CascadeMVSNet(load_config(config, [])).train()
    shapes: Counter = Counter()

    def hook(_m: nn.Module, _args: object, out: Tensor) -> None:
        # a conv-BatchNorm-ReLU block's output has its BatchNorm input's shape and order
        if wide_groups(out) is not None:
            shapes[tuple(out.shape)] += 1

    blocks = [m for m in net.modules() if isinstance(getattr(m, "bn", None), nn.BatchNorm2d)]
    hooks = [m.register_forward_hook(hook) for m in blocks]
    try:
        with torch.no_grad():
            net(bench_batch(size, views, batch))
    finally:
        for h in hooks:
            h.remove()
    return shapes


def _wide_bn(bn: nn.Module, x: Tensor) -> Tensor:
    from mvskit.nn.batchnorm import batch_norm

    return batch_norm(x, bn)


def _torch_upsample(x: Tensor) -> Tensor:
    return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=True)


def bench_batchnorm(shapes: Counter, repeats: int) -> list[dict]:
    rows = []
    for shape, calls in sorted(shapes.items(), key=lambda kv: -kv[0][0] * kv[0][2] * kv[0][3]):
        gen = torch.Generator().manual_seed(0)
        x = (3.0 * torch.randn(shape, generator=gen) + 1.0).contiguous(
            memory_format=torch.channels_last
        )
        g = torch.randn(shape, generator=gen).contiguous(memory_format=torch.channels_last)
        mods = {k: nn.BatchNorm2d(shape[1]).train() for k in ("torch", "mvskit")}
        apply: dict[str, Callable[[Tensor], Tensor]] = {
            "torch": mods["torch"],
            "mvskit": functools.partial(_wide_bn, mods["mvskit"]),
        }
        rows.append(
            {"op": "batchnorm", "shape": shape, "calls": calls, **_compare(apply, x, g, repeats)}
        )
    return rows


def bench_upsample(size: tuple[int, int], batch: int, views: int, repeats: int) -> list[dict]:
    from mvskit.nn.upsample import upsample2x

    rows = []
    H, W = size
    for stride in (8, 4, 2):
        shape = (batch, 64, H // stride, W // stride)
        gen = torch.Generator().manual_seed(stride)
        x = torch.randn(shape, generator=gen)
        g = torch.randn(batch, 64, 2 * shape[2], 2 * shape[3], generator=gen)
        apply: dict[str, Callable[[Tensor], Tensor]] = {
            "torch": _torch_upsample,
            "mvskit": upsample2x,
        }
        rows.append(
            {"op": "upsample2x", "shape": shape, "calls": views, **_compare(apply, x, g, repeats)}
        )
    return rows


def print_rows(rows: list[dict]) -> None:
    print(
        f"{'operator':11s} {'shape':22s} {'calls':>5s} {'torch ms':>9s} {'mvskit ms':>9s} "
        f"{'/torch':>7s} {'max rel diff':>12s}"
    )
    for r in rows:
        print(
            f"{r['op']:11s} {tuple(r['shape'])!s:22s} {r['calls']:5d} {r['torch']:9.2f} "
            f"{r['mvskit']:9.2f} {r['mvskit'] / r['torch']:6.2f}x {r['diff']:12.1e}"
        )
    print("\nper training step (times the calls):")
    for op in dict.fromkeys(r["op"] for r in rows):
        mine = [r for r in rows if r["op"] == op]
        t = sum(r["torch"] * r["calls"] for r in mine)
        m = sum(r["mvskit"] * r["calls"] for r in mine)
        print(f"{op:11s} torch {t:8.1f} ms  mvskit {m:8.1f} ms  {m / t:5.2f}x")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="icg_mvsnet")
    parser.add_argument("--size", default="128x192", help="HxW")
    parser.add_argument("--views", type=int, default=5)
    parser.add_argument("--batch", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    h, w = (int(v) for v in args.size.split("x"))
    print(
        f"training operators, {args.config}, {h}x{w}, V={args.views}, batch {args.batch}, "
        f"{torch.get_num_threads()} thread(s), median of {args.repeats} forward+backward"
    )
    shapes = batchnorm_shapes(args.config, (h, w), args.views, args.batch)
    rows = bench_batchnorm(shapes, args.repeats)
    rows += bench_upsample((h, w), args.batch, args.views, args.repeats)
    print_rows(rows)


if __name__ == "__main__":
    main()
