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
  (:func:`mvskit.nn.upsample.upsample2x` against ``F.interpolate``) at its three levels;
- ``gates``: Intra-View Fusion's gated sum ``top + x a_w a_h`` at the pyramid's three
  lateral levels (:func:`mvskit_icg.ivf_fpn.gated_sum` with its compiled loops, against
  the same function with :data:`mvskit_icg.ivf_fpn.COMPILED_GATES` off: torch's
  operations), the gradients of the map and of both gates;
- ``taps``: the regularizers' 3x3x3 plane convolutions (:class:`mvskit.nn.PlaneConv3d`
  with a depth-3 kernel) at the shapes one training forward gives them, recorded with
  forward hooks: the outer depth taps convolving views of each batch item's planes
  (its own backward), against copies of the planes summed into slices of the output
  (:data:`mvskit.nn.layers.DEPTH_TAP_VIEWS` off); the gradients of the input and the
  weight;
- ``sample``: the plane sweep's bilinear sampling (:func:`mvskit.geometry.warping.sample`,
  whose backward is a compiled scatter, against ``F.grid_sample``) at each warp of one
  training forward, with the sampling grids that forward computed.

Prints per shape the calls per training step, both times in ms, mvskit's time over
torch's, and the largest relative difference of the outputs and input gradients; then per
operator the times summed over one step's calls.

``--ops`` also takes ``convolution``: not an operator mvskit computes differently, but the
rate its convolutions run at. Every 2-D convolution and transposed convolution of one
training forward (recorded with a ``TorchFunctionMode``: shapes, strides, padding, calls)
runs forward plus backward (the input gradient where the step needs one, and the weight
gradient) against the three matrix products of the same sizes (``torch.mm`` of the
im2col matrix, ``M = N H_out W_out`` by ``K = C_in k_h k_w`` by ``C_out``; for a
transposed convolution ``N H_in W_in`` by ``C_in`` by ``C_out k_h k_w``), the two
alternating; it prints the GFLOP/s of both and the convolution's time over the products'.
A ratio at or below 1 says a convolution runs at least at the machine's matrix-product
rate for its sizes. The last line gives the step's convolutions at the fastest product
rate of the run: what they would take if every one of them ran at it.
"""

from __future__ import annotations

import argparse
import functools
import math
import statistics
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import cast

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


def _hooked_forward(
    config: str,
    size: tuple[int, int],
    views: int,
    batch: int,
    select: Callable[[nn.Module], bool],
    hook: Callable[..., None],
) -> None:
    """One forward of ``config``'s network in training mode (batch statistics, no
    autograd) with the forward ``hook`` on each module that ``select`` picks."""
    from mvskit import CascadeMVSNet, load_config
    from mvskit.profiling.forward import bench_batch

    net = CascadeMVSNet(load_config(config, [])).train()
    hooks = [m.register_forward_hook(hook) for m in net.modules() if select(m)]
    try:
        with torch.no_grad():
            net(bench_batch(size, views, batch))
    finally:
        for h in hooks:
            h.remove()


def batchnorm_shapes(config: str, size: tuple[int, int], views: int, batch: int) -> Counter:
    """Input shapes (and calls per step) of the training-mode BatchNorms that the wide
    view serves, recorded in one training forward of ``config``'s network."""
    from mvskit.nn.batchnorm import wide_groups

    shapes: Counter = Counter()

    def hook(_m: nn.Module, _args: object, out: Tensor) -> None:
        # a conv-BatchNorm-ReLU block's output has its BatchNorm input's shape and order
        if wide_groups(out) is not None:
            shapes[tuple(out.shape)] += 1

    def select(m: nn.Module) -> bool:
        return isinstance(getattr(m, "bn", None), nn.BatchNorm2d)

    _hooked_forward(config, size, views, batch, select, hook)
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


def _switched_row(
    op: str, shape: tuple, calls: int, step: Callable[[bool], list[Tensor]], repeats: int
) -> dict:
    """A row for an operator whose mvskit path is a switch: ``step(False)`` (torch's
    operations) against ``step(True)`` alternating, and the largest relative difference of
    the tensors the two return (output and gradients)."""
    ms = _median_ms(
        {"torch": functools.partial(step, False), "mvskit": functools.partial(step, True)},
        repeats,
    )
    diff = max(_rel(a, b) for a, b in zip(step(True), step(False), strict=True))
    return {"op": op, "shape": shape, "calls": calls, **ms, "diff": diff}


def _gated_step(leaves: list[Tensor], g: Tensor, compiled: bool) -> list[Tensor]:
    """Forward and backward of the gated sum on fresh leaves, with its compiled loops or
    torch's operations; the output and the gradients of the four inputs."""
    import mvskit_icg.ivf_fpn as ivf

    ivf.COMPILED_GATES = compiled
    try:
        args = [t.detach().requires_grad_() for t in leaves]
        out = ivf.gated_sum(*args)
        out.backward(g)
        return [out.detach()] + [a.grad for a in args if a.grad is not None]
    finally:
        ivf.COMPILED_GATES = True


def bench_gates(size: tuple[int, int], batch: int, views: int, repeats: int) -> list[dict]:
    rows = []
    H, W = size
    for stride in (4, 2, 1):
        shape = (batch, 64, H // stride, W // stride)
        gen = torch.Generator().manual_seed(stride)
        N, C, h, w = shape
        leaves = [
            torch.randn(shape, generator=gen),
            torch.randn(shape, generator=gen),
            torch.rand(N, C, h, 1, generator=gen),
            torch.rand(N, C, 1, w, generator=gen),
        ]
        g = torch.randn(shape, generator=gen)
        rows.append(
            _switched_row("gates", shape, views, functools.partial(_gated_step, leaves, g), repeats)
        )
    return rows


def depth_tap_shapes(config: str, size: tuple[int, int], views: int, batch: int) -> Counter:
    """``(input shape, channels-last, weight shape, depth) -> calls`` of the depth-3
    :class:`~mvskit.nn.PlaneConv3d` convolutions in one training forward of ``config``."""
    from mvskit.nn import PlaneConv3d

    shapes: Counter = Counter()

    def hook(m: nn.Module, args: tuple, _out: Tensor) -> None:
        x, depth = args[0], args[1]
        cl = x.is_contiguous(memory_format=torch.channels_last)
        shapes[(tuple(x.shape), cl, tuple(m.weight.shape), int(depth))] += 1

    def select(m: nn.Module) -> bool:
        return isinstance(m, PlaneConv3d) and m.kernel_size[0] == 3

    _hooked_forward(config, size, views, batch, select, hook)
    return shapes


def _tap_step(conv: nn.Module, x: Tensor, g: Tensor, depth: int, views: bool) -> list[Tensor]:
    from mvskit.nn import layers

    layers.DEPTH_TAP_VIEWS = views
    try:
        conv.zero_grad(set_to_none=True)
        inp = x.detach().requires_grad_()
        out = conv(inp, depth)
        out.backward(g)
        return [out.detach(), cast(Tensor, inp.grad), cast(Tensor, conv.weight.grad)]
    finally:
        layers.DEPTH_TAP_VIEWS = True


def bench_taps(shapes: Counter, repeats: int) -> list[dict]:
    from mvskit.nn import PlaneConv3d

    rows = []
    for (shape, cl, wshape, depth), calls in sorted(
        shapes.items(), key=lambda kv: -math.prod(kv[0][0])
    ):
        gen = torch.Generator().manual_seed(0)
        conv = PlaneConv3d(wshape[1], wshape[0], 3, 1, 1)
        fmt = torch.channels_last if cl else torch.contiguous_format
        x = torch.randn(shape, generator=gen).contiguous(memory_format=fmt)
        g = torch.randn(shape[0], wshape[0], *shape[2:], generator=gen).contiguous(
            memory_format=fmt
        )
        rows.append(
            _switched_row(
                "taps", shape, calls, functools.partial(_tap_step, conv, x, g, depth), repeats
            )
        )
    return rows


def _record_forward(
    config: str,
    size: tuple[int, int],
    views: int,
    batch: int,
    on_call: Callable[..., None],
    overrides: Sequence[str] = (),
) -> None:
    """Runs one training forward of ``config``'s network (with ``overrides``, ``key=value``
    as ``--set`` takes them) and calls ``on_call(func, args, kwargs)`` for every torch
    function it calls (a ``TorchFunctionMode``)."""
    from torch.overrides import TorchFunctionMode

    from mvskit import CascadeMVSNet, load_config
    from mvskit.profiling.forward import bench_batch

    net = CascadeMVSNet(load_config(config, list(overrides))).train()

    class Record(TorchFunctionMode):
        def __torch_function__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
            kwargs = kwargs or {}
            on_call(func, args, kwargs)
            return func(*args, **kwargs)

    with Record():
        net(bench_batch(size, views, batch))


def convolution_shapes(
    config: str, size: tuple[int, int], views: int, batch: int, overrides: Sequence[str] = ()
) -> Counter:
    """``(kind, input shape, weight shape, stride, padding, output padding, channels
    last)`` of every convolution in one training forward of ``config``'s network, with
    its calls."""
    shapes: Counter = Counter()

    def pair(v: object) -> tuple[int, int]:
        return (v, v) if isinstance(v, int) else tuple(v)  # type: ignore[return-value]

    def on_call(func: object, args: tuple, kwargs: dict) -> None:
        if func not in (F.conv2d, F.conv_transpose2d):
            return
        names = ["stride", "padding", "output_padding", "groups"]
        given = dict(zip(names, args[3:]))
        given.update({k: v for k, v in kwargs.items() if k in names})
        if int(given.get("groups", 1)) != 1:
            return
        kind = "conv" if func is F.conv2d else "deconv"
        stride = pair(given.get("stride", 1))
        pad = pair(given.get("padding", 0))
        out_pad = pair(given.get("output_padding", 0)) if kind == "deconv" else (0, 0)
        x = args[0]
        cl = x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
        shapes[(kind, tuple(x.shape), tuple(args[1].shape), stride, pad, out_pad, cl)] += 1

    _record_forward(config, size, views, batch, on_call, overrides)
    return shapes


def _product_sizes(key: tuple) -> tuple[int, int, int]:
    """``(M, K, N)`` of the matrix product a convolution of ``key`` amounts to."""
    kind, (n, cin, h, w), wshape, stride, pad, _out_pad, _cl = key
    if kind == "conv":
        cout, _, kh, kw = wshape
        ho = (h + 2 * pad[0] - kh) // stride[0] + 1
        wo = (w + 2 * pad[1] - kw) // stride[1] + 1
        return n * ho * wo, cin * kh * kw, cout
    _, cout, kh, kw = wshape
    return n * h * w, cin, cout * kh * kw


def _convolution_case(key: tuple, seed: int = 0) -> tuple[Callable[[], None], bool]:
    """One forward plus backward of the convolution ``key`` on random tensors of its shapes
    and memory order (the input gradient where a training step needs one: every input
    but the images), as a function, and whether it forms the input gradient."""
    kind, xshape, wshape, stride, pad, out_pad, cl = key
    gen = torch.Generator().manual_seed(seed)
    needs_input = xshape[1] != 3
    fmt = torch.channels_last if cl else torch.contiguous_format
    x = torch.randn(xshape, generator=gen).contiguous(memory_format=fmt)
    x.requires_grad_(needs_input)
    wt = torch.randn(wshape, generator=gen).requires_grad_()

    def forward() -> Tensor:
        if kind == "conv":
            return F.conv2d(x, wt, None, stride, pad)
        return F.conv_transpose2d(x, wt, None, stride, pad, out_pad)

    g = torch.randn(forward().shape, generator=gen).contiguous(memory_format=fmt)

    def conv() -> None:
        forward().backward(g)
        x.grad = wt.grad = None

    return conv, needs_input


def _time_convolution(key: tuple, repeats: int) -> dict:
    """Forward plus backward of the convolution ``key`` and of its three matrix products,
    alternating: the median ms of each and the GFLOP of one call."""
    conv, needs_input = _convolution_case(key)
    gen = torch.Generator().manual_seed(1)
    M, K, N = _product_sizes(key)
    a = torch.randn(M, K, generator=gen).requires_grad_(needs_input)
    b = torch.randn(K, N, generator=gen).requires_grad_()
    gm = torch.randn(M, N, generator=gen)

    def product() -> None:
        (a @ b).backward(gm)
        a.grad = b.grad = None

    ms = _median_ms({"conv": conv, "product": product}, repeats)
    return {"gflop": 2 * M * K * N * (3 if needs_input else 2) / 1e9, **ms}


def convolution_replay(shapes: Counter) -> Callable[[], None]:
    """A training step's convolutions alone: every convolution of ``shapes``
    (:func:`convolution_shapes`) forward plus backward as many times as the step calls it,
    on tensors of its shapes and memory order made once. Each call finds its operands in
    the cache more often than inside a step, so this is if anything faster than the
    step's own convolutions."""
    cases = [(_convolution_case(key)[0], calls) for key, calls in shapes.items()]

    def replay() -> None:
        for conv, calls in cases:
            for _ in range(calls):
                conv()

    return replay


def bench_convolutions(shapes: Counter, repeats: int) -> list[dict]:
    by_work = sorted(shapes.items(), key=lambda kv: -kv[1] * math.prod(_product_sizes(kv[0])))
    return [
        {"key": key, "calls": calls, **_time_convolution(key, repeats)} for key, calls in by_work
    ]


def print_convolutions(rows: list[dict]) -> None:
    print(
        f"\n{'convolution':48s} {'calls':>5s} {'GFLOP':>6s} {'conv ms':>8s} {'GF/s':>5s} "
        f"{'mm ms':>7s} {'GF/s':>5s} {'/mm':>6s}"
    )
    for r in rows:
        kind, xshape, wshape, stride, _pad, _op, cl = r["key"]
        label = f"{kind} {xshape} w{tuple(wshape)} s{stride[0]}{' cl' if cl else ''}"
        print(
            f"{label:48s} {r['calls']:5d} {r['gflop']:6.3f} {r['conv']:8.2f} "
            f"{r['gflop'] / r['conv'] * 1e3:5.1f} {r['product']:7.2f} "
            f"{r['gflop'] / r['product'] * 1e3:5.1f} {r['conv'] / r['product']:5.2f}x"
        )
    c = sum(r["conv"] * r["calls"] for r in rows)
    flop = sum(r["gflop"] * r["calls"] for r in rows)
    best = max(rows, key=lambda r: r["gflop"] / r["product"])
    rate = best["gflop"] / best["product"] * 1e3
    print(
        f"per training step (times the calls): {flop:.2f} GFLOP in {c:.1f} ms of "
        f"convolutions ({flop / c * 1e3:.1f} GFLOP/s); the fastest of these matrix products "
        f"ran at {rate:.1f} GFLOP/s, at which the step's convolutions would take "
        f"{flop / rate * 1e3:.1f} ms ({flop / rate * 1e3 / c:.2f}x their time)"
    )


def sample_calls(config: str, size: tuple[int, int], views: int, batch: int) -> list[tuple]:
    """``(input shape, grid)`` of every ``grid_sample`` call in one training forward of
    ``config``'s network (the grids as computed there), in call order."""
    calls: list[tuple] = []

    def on_call(func: object, args: tuple, kwargs: dict) -> None:
        if func is F.grid_sample:
            calls.append((tuple(args[0].shape), args[1].detach().clone()))

    _record_forward(config, size, views, batch, on_call)
    return calls


def _torch_sample(grid: Tensor, x: Tensor) -> Tensor:
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def _mvskit_sample(grid: Tensor, x: Tensor) -> Tensor:
    from mvskit.geometry.warping import sample

    return sample(x, grid)


def bench_sample(calls: list[tuple], repeats: int) -> list[dict]:
    rows = []
    for shape, grid in calls:
        gen = torch.Generator().manual_seed(0)
        x = torch.randn(shape, generator=gen)
        g = torch.randn(shape[0], shape[1], *grid.shape[1:3], generator=gen)
        apply: dict[str, Callable[[Tensor], Tensor]] = {
            "torch": functools.partial(_torch_sample, grid),
            "mvskit": functools.partial(_mvskit_sample, grid),
        }
        rows.append({"op": "sample", "shape": shape, "calls": 1, **_compare(apply, x, g, repeats)})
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
    parser.add_argument(
        "--ops",
        default="batchnorm,upsample2x,gates,taps,sample",
        help="comma-separated: batchnorm, upsample2x, gates, taps, sample, convolution (the "
        "convolutions' rate against matrix products of their sizes)",
    )
    args = parser.parse_args(argv)
    ops = [o.strip() for o in args.ops.split(",") if o.strip()]
    known = ("batchnorm", "upsample2x", "gates", "taps", "sample", "convolution")
    unknown = sorted(set(ops) - set(known))
    if unknown:
        parser.error(f"--ops: unknown {', '.join(unknown)}; expected {', '.join(known)}")
    torch.set_num_threads(args.threads)
    h, w = (int(v) for v in args.size.split("x"))
    print(
        f"training operators, {args.config}, {h}x{w}, V={args.views}, batch {args.batch}, "
        f"{torch.get_num_threads()} thread(s), median of {args.repeats} forward+backward"
    )
    rows = []
    if "batchnorm" in ops:
        shapes = batchnorm_shapes(args.config, (h, w), args.views, args.batch)
        rows += bench_batchnorm(shapes, args.repeats)
    if "upsample2x" in ops:
        rows += bench_upsample((h, w), args.batch, args.views, args.repeats)
    if "gates" in ops:
        rows += bench_gates((h, w), args.batch, args.views, args.repeats)
    if "taps" in ops:
        rows += bench_taps(
            depth_tap_shapes(args.config, (h, w), args.views, args.batch), args.repeats
        )
    if "sample" in ops:
        rows += bench_sample(
            sample_calls(args.config, (h, w), args.views, args.batch), args.repeats
        )
    if rows:
        print_rows(rows)
    if "convolution" in ops:
        conv_shapes = convolution_shapes(args.config, (h, w), args.views, args.batch)
        print_convolutions(bench_convolutions(conv_shapes, args.repeats))


if __name__ == "__main__":
    main()
