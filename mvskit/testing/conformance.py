"""Conformance checks every registered component must pass.

Each stage component is checked inside a tiny cascade network in which it replaces the
component of its slot (the rest: ``mvskit.fpn`` with base width 8, ``mvskit.inverse_depth``,
``mvskit.group_correlation``, ``mvskit.reg2d``), so it receives real contexts, previous
stages and sizes from assembly. A component may set ``Component.test_config`` (settings
for such a tiny instance) when its defaults do not fit. Every check runs on a batch of two
samples that differ in images, intrinsics, poses and depth range (:func:`mixed_batch`).

Checks (each a function ``check_*(name, registry=None)`` raising ``AssertionError``; the
kinds each applies to are in :data:`APPLIES_TO`, and calling one on another kind raises
:class:`NotApplicable`):

- :func:`check_contract` (every kind): assembles, every instance keeps the config it was
  built with and the spec assembly gave it, runs in eval and train mode, and every
  output has the documented shape; declared channels and strides match what the extractor
  produces.
- :func:`check_batch_independence` (every kind): in eval mode each sample's outputs equal
  those of the same sample run alone, and do not depend on its position in the batch.
- :func:`check_gradients` (extractors, aggregators, regularizers): float64 ``gradcheck``
  (fast mode) of the component on the inputs it received in the network.
- :func:`check_grad_paths` (extractors, aggregators, regularizers): the component gives
  the same result with and without autograd (many have a separate in-place path for
  inference).
- :func:`check_source_permutation` (aggregators): invariant to the order of the sources.
- :func:`check_streamed_sources` (aggregators): one that sets ``streams_sources`` gives
  the same result to the bit from the sources one at a time as from the whole warped
  tensor; any other is handed the whole tensor, also in inference.
- :func:`check_responds_to_sources` (aggregators): moving one source of one sample to
  the wrong depth (its warped volume shifted by one plane) changes that sample's cost and
  no other sample's.
- :func:`check_translation_equivariance` (regularizers): shifting the cost volume (and
  the images and previous stage the regularizer may read) by one ``size_multiple`` in
  each image direction shifts the logits by as much, away from the borders (farther than
  :data:`EQUIVARIANCE_MARGIN` size multiples, where zero padding and the wrapped edge
  cannot reach).
- :func:`check_hypotheses` (samplers): strictly monotonic along D at every stage; at the
  first stage the same planes at every pixel, the extreme planes exactly at the sample's
  near and far bounds, and independent of the images.
- :func:`check_features` (extractors): ``num_stages`` maps, coarse to fine, each with its
  declared channels and stride at several input sizes.

Use them from a plugin's own tests; :func:`cases` lists only the checks that apply to each
component, so no case passes without checking anything::

    from mvskit.testing import conformance

    @pytest.mark.parametrize(
        ("name", "check"), conformance.cases(distribution="my-plugin"), ids=conformance.case_id
    )
    def test_conformance(name, check):
        check(name)
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from typing import Any

import torch
from torch import Tensor

from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.records import MVSBatch, StageContext
from mvskit.kernel.registry import Registry, get_registry
from mvskit.kernel.slots import SLOTS, slot_of
from mvskit.network import CascadeMVSNet
from mvskit.testing.strategies import rigid_inverse

BASE_MODEL: dict[str, Any] = {
    "num_stages": 4,
    "feature": {"type": "mvskit.fpn", "base_channels": 8},
    "sampler": {"type": "mvskit.inverse_depth", "num_hypotheses": [4, 4, 3, 3]},
    "aggregator": {"type": "mvskit.group_correlation", "groups": [8, 8, 4, 4]},
    "regularizer": {"type": "mvskit.reg2d", "base_channels": 4},
}

IMAGE_SIZE = (64, 64)


def _explain(what: str) -> Callable[[str], str]:
    """An ``assert_close`` message: ``what``, then the comparison's own report."""
    return lambda report: f"{what}\n{report}"


class NotApplicable(Exception):
    """A check was called on a component of a kind it does not apply to."""


def component_names(
    kind: ComponentKind | str | None = None,
    *,
    distribution: str | None = None,
    registry: Registry | None = None,
) -> list[str]:
    """Names of the registered stage components (optionally of one kind/distribution)."""
    registry = registry or get_registry()
    kinds = [ComponentKind(kind)] if kind is not None else [s.kind for s in SLOTS]
    return [
        e.name
        for k in kinds
        for e in registry.components(k)
        if distribution is None or e.plugin.distribution == distribution
    ]


def tiny_network(
    name: str, registry: Registry | None = None, dtype: torch.dtype = torch.float32
) -> CascadeMVSNet:
    """The tiny network with ``name`` in its slot (random weights, seeded)."""
    registry = registry or get_registry()
    entry = _entry(name, registry)
    model = copy.deepcopy(BASE_MODEL)
    model[_slot(entry.kind)] = {"type": name, **entry.cls.test_config}
    torch.manual_seed(0)
    net = CascadeMVSNet.from_config({"model": model}, registry=registry)
    return net.to(dtype)


def _orbit_rig(
    num_views: int, distance: float, step: float, axis: Tensor, world: tuple[Tensor, Tensor]
) -> Tensor:
    """``cam_from_world`` :math:`(V, 4, 4)` of views orbiting the point ``distance`` ahead
    of the reference about ``axis``, by ``step * v * (-1)^v`` radians for view ``v``, in
    the world frame ``world_from_ref = [R_w | t_w]`` (composed and inverted in closed form)."""
    R_w, t_w = world
    target = torch.tensor([0.0, 0.0, distance], dtype=torch.float64)
    a = axis / axis.norm()
    cross = torch.tensor(
        [[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]], dtype=torch.float64
    )
    poses = []
    for v in range(num_views):
        angle = step * v * (-1) ** v
        R = (
            torch.eye(3, dtype=torch.float64)
            + math.sin(angle) * cross
            + (1 - math.cos(angle)) * cross @ cross
        )
        centre = target - R @ target
        poses.append(rigid_inverse(R_w @ R, R_w @ centre + t_w))
    return torch.stack(poses)


def tiny_batch(
    batch_size: int = 2, num_views: int = 3, dtype: torch.dtype = torch.float32, seed: int = 0
) -> MVSBatch:
    """A random but geometrically sensible batch: sources orbit a point 600 units ahead.

    Every sample has the same cameras and depth range (only the images differ); the checks
    use :func:`mixed_batch`, whose samples differ in everything.
    """
    gen = torch.Generator().manual_seed(seed)
    H, W = IMAGE_SIZE
    K = torch.tensor([[80.0, 0, (W - 1) / 2], [0, 80.0, (H - 1) / 2], [0, 0, 1]])
    world = (torch.eye(3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64))
    E = _orbit_rig(num_views, 600.0, 0.06, torch.tensor([0.0, 1.0, 0.0]), world).float()
    return MVSBatch(
        images=torch.rand(batch_size, num_views, 3, H, W, generator=gen),
        intrinsics=K.expand(batch_size, num_views, 3, 3).clone(),
        cam_from_world=E.expand(batch_size, num_views, 4, 4).clone(),
        depth_range=torch.tensor([[400.0, 900.0]]).expand(batch_size, 2).clone(),
    ).to(dtype=dtype)


def mixed_batch(
    batch_size: int = 2,
    num_views: int = 3,
    dtype: torch.dtype = torch.float32,
    seed: int = 0,
    size: tuple[int, int] = IMAGE_SIZE,
) -> MVSBatch:
    """A batch whose samples differ in images, intrinsics, poses and depth range.

    Sample ``b`` looks at a point ``600 (1 + 0.4 b)`` ahead with its own focal length and
    principal point, its sources orbit that point about their own axis by their own angle,
    its world frame is its own rigid transform of the reference camera, and its depth range
    ``[400, 900] (1 + 0.4 b)`` brackets the point. Sample 0 is :func:`tiny_batch`'s (at
    other image sizes ``size``, the focal lengths scale with the width).
    """
    gen = torch.Generator().manual_seed(seed)
    H, W = size
    Ks, Es, ranges = [], [], []
    for b in range(batch_size):
        scale = 1 + 0.4 * b
        f = 80.0 * (1 + 0.15 * b) * W / IMAGE_SIZE[1]
        cx, cy = (W - 1) / 2 + 2.5 * b, (H - 1) / 2 - 1.5 * b
        Ks.append(torch.tensor([[f, 0, cx], [0, f * (1 + 0.05 * b), cy], [0, 0, 1]]))
        axis = torch.tensor([0.3 * b, 1.0, -0.2 * b], dtype=torch.float64)
        c, s = math.cos(0.5 * b), math.sin(0.5 * b)
        R_w = torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=torch.float64)
        t_w = torch.tensor([30.0 * b, -50.0 * b, 20.0 * b], dtype=torch.float64)
        Es.append(_orbit_rig(num_views, 600.0 * scale, 0.06 * (1 + 0.3 * b), axis, (R_w, t_w)))
        ranges.append(torch.tensor([400.0 * scale, 900.0 * scale]))
    return MVSBatch(
        images=torch.rand(batch_size, num_views, 3, H, W, generator=gen),
        intrinsics=torch.stack(Ks)[:, None].expand(batch_size, num_views, 3, 3).clone(),
        cam_from_world=torch.stack(Es).float(),
        depth_range=torch.stack(ranges),
    ).to(dtype=dtype)


def select(batch: MVSBatch, samples: Sequence[int]) -> MVSBatch:
    """The samples ``samples`` of ``batch``, in that order."""
    idx = torch.tensor(list(samples))
    return replace(
        batch,
        images=batch.images[idx],
        intrinsics=batch.intrinsics[idx],
        cam_from_world=batch.cam_from_world[idx],
        depth_range=batch.depth_range[idx],
    )


def _entry(name: str, registry: Registry) -> Any:
    for s in SLOTS:
        try:
            return registry.get(s.kind, name)
        except KeyError:
            continue
    raise AssertionError(f"{name} is not a registered stage component")


def _slot(kind: ComponentKind) -> str:
    found = slot_of(kind)
    if found is None:
        raise AssertionError(f"{kind.value} components have no slot in a network")
    return found.name


def _stage_component(net: CascadeMVSNet, slot: str, stage: int) -> Any:
    return {
        "sampler": net.samplers,
        "aggregator": net.aggregators,
        "regularizer": net.regularizers,
    }[slot][stage]


def _require(check: Callable[..., None], name: str, registry: Registry | None) -> ComponentKind:
    """The kind of ``name``; raises :class:`NotApplicable` where ``check`` does not apply."""
    kind: ComponentKind = _entry(name, registry or get_registry()).kind
    if kind not in APPLIES_TO[check.__name__]:
        raise NotApplicable(f"{check.__name__} does not apply to {name} (a {kind.value})")
    return kind


def _whole(arg: Any) -> Any:
    """A :class:`~mvskit.kernel.interfaces.WarpedSources` argument as the one
    :math:`(B, S, C, D, h, w)` tensor it stands for (a stream is warped again each time it
    is iterated, so reading it here leaves the forward's own pass untouched)."""
    if isinstance(arg, Tensor) or not hasattr(arg, "__iter__") or not hasattr(arg, "__len__"):
        return arg
    return torch.cat(list(arg), dim=1)


class _Sources:
    """The sources of a warped tensor :math:`(B, S, C, D, h, w)` one at a time."""

    def __init__(self, warped: Tensor) -> None:
        self.warped = warped

    def __len__(self) -> int:
        return int(self.warped.shape[1])

    def __iter__(self) -> Iterator[Tensor]:
        return (self.warped[:, i : i + 1].clone() for i in range(len(self)))


def capture(
    net: CascadeMVSNet, slot: str, batch: MVSBatch, *, whole: bool = True
) -> list[tuple[tuple, StageContext]]:
    """The positional inputs each stage's ``slot`` component received in one forward
    (without autograd); ``whole``: sources handed one at a time as one tensor."""
    seen: list[tuple[tuple, StageContext]] = []
    hooks = []
    for s in range(net.num_stages):
        comp = _stage_component(net, slot, s)

        def hook(_m: Any, args: tuple) -> None:
            ctx = next(a for a in args if isinstance(a, StageContext))
            given = (_whole(a) if whole else a for a in args if not isinstance(a, StageContext))
            seen.append((tuple(given), ctx))

        hooks.append(comp.register_forward_pre_hook(hook))
    try:
        with torch.no_grad():
            net(batch)
    finally:
        for h in hooks:
            h.remove()
    return seen


def _check_holds_config_and_spec(name: str, kind: ComponentKind, net: CascadeMVSNet) -> None:
    """Every instance of ``name`` keeps the config it was built with (of its class's
    ``Config``, with ``type`` its name) and the spec assembly gave it: the stage's typed
    spec at that stage's index, or the number of stages for an extractor."""
    found = slot_of(kind)
    assert found is not None
    stages = len(net.strides)
    if found.per_stage:
        instances = [
            (f"stage {i + 1}", _stage_component(net, found.name, i)) for i in range(stages)
        ]
    else:
        instances = [("extractor", net.feature)]
    for i, (where, comp) in enumerate(instances):
        config = getattr(comp, "config", None)
        assert isinstance(config, type(comp).Config) and config.type == name, (
            f"{name} ({where}): .config is {config!r}, not the {type(comp).__name__}.Config "
            "it was built with"
        )
        spec = getattr(comp, "spec", None)
        if found.spec is None:
            assert spec == stages, f"{name}: .spec is {spec!r}, not the {stages} stages"
        else:
            assert isinstance(spec, found.spec) and spec.index == i, (
                f"{name} ({where}): .spec is {spec!r}, not the stage's {found.spec.__name__}"
            )


def check_contract(name: str, registry: Registry | None = None) -> None:
    kind = _require(check_contract, name, registry)
    net = tiny_network(name, registry)
    _check_holds_config_and_spec(name, kind, net)
    batch = mixed_batch()
    B, (H, W) = batch.batch_size, batch.image_size
    for train in (False, True):
        net.train(train)
        out = net(batch)
        assert out.depth.shape == (B, H, W), f"{name}: final depth {tuple(out.depth.shape)}"
        assert out.confidence.shape == (B, H, W)
        for s, (stage, stride) in enumerate(zip(out.stages, net.strides)):
            h, w = H // stride, W // stride
            D = net.samplers[s].num_hypotheses
            where = f"{name} ({'train' if train else 'eval'}), stage {s + 1}"
            assert stage.hypotheses.shape == (B, D, h, w), f"{where}: hypotheses"
            assert stage.prob.shape == (B, D, h, w), f"{where}: prob"
            assert stage.depth.shape == (B, h, w) and stage.confidence.shape == (B, h, w)
            assert torch.isfinite(stage.prob).all(), f"{where}: non-finite probabilities"
            torch.testing.assert_close(stage.prob.sum(1), torch.ones(B, h, w))
            agg, sampler, reg = (
                _stage_component(net, slot, s) for slot in ("aggregator", "sampler", "regularizer")
            )
            spec = agg.cost_spec
            if spec is not None:
                assert stage.cost is not None and stage.cost.shape == (
                    B,
                    spec.channels,
                    spec.num_hypotheses,
                    h,
                    w,
                ), f"{where}: shared cost"
            for key in agg.provides | sampler.provides | reg.provides:
                assert key in stage.extras, f"{where}: declared extra {key!r} missing"
    net.eval()
    with torch.no_grad():
        feats = net.feature(batch.images[:, 0])
    for f, info in zip(feats, net.feature.feature_info):
        assert f.shape[1] == info.channels, (
            f"{name}: declared {info.channels} channels, produced {f.shape[1]}"
        )
        assert f.shape[-1] * info.stride == W, f"{name}: declared stride {info.stride}"
    for s, ((vol,), _ctx) in enumerate(capture(net, "regularizer", batch)):
        assert vol.shape[1] == net.aggregators[s].out_channels, (
            f"{name}: aggregator declared {net.aggregators[s].out_channels} output channels, "
            f"produced {vol.shape[1]} at stage {s + 1}"
        )


def _same_sample(
    name: str, got: Any, want: Any, i: int, what: str, tol: tuple[float, float]
) -> None:
    for s, (x, y) in enumerate(zip(got.stages, want.stages)):
        for field in ("hypotheses", "prob", "depth", "confidence"):
            torch.testing.assert_close(
                getattr(x, field),
                getattr(y, field),
                rtol=tol[0],
                atol=tol[1],
                msg=_explain(f"{name}: stage {s + 1} {field} of sample {i} {what}"),
            )


def check_batch_independence(name: str, registry: Registry | None = None) -> None:
    _require(check_batch_independence, name, registry)
    net = tiny_network(name, registry, dtype=torch.float64).eval()
    batch = mixed_batch(dtype=torch.float64)  # two samples that differ in everything
    tol = (1e-7, 1e-9)
    with torch.no_grad():
        both = net(batch)
        swapped = net(select(batch, [1, 0]))
        for i in range(2):
            alone = net(select(batch, [i]))
            _same_sample(name, _pick(both, i), alone, i, f"depend on sample {1 - i}", tol)
            _same_sample(
                name, _pick(swapped, 1 - i), alone, i, "depend on its position in the batch", tol
            )


def _pick(out: Any, i: int) -> Any:
    stages = [
        replace(
            st,
            hypotheses=st.hypotheses[i : i + 1],
            prob=st.prob[i : i + 1],
            depth=st.depth[i : i + 1],
            confidence=st.confidence[i : i + 1],
        )
        for st in out.stages
    ]
    return replace(out, stages=stages)


def check_gradients(name: str, registry: Registry | None = None) -> None:
    kind = _require(check_gradients, name, registry)
    net = tiny_network(name, registry, dtype=torch.float64).eval()
    batch = mixed_batch(dtype=torch.float64)
    if kind == ComponentKind.FEATURE_EXTRACTOR:
        x = batch.images[:, 0, :, :16, :16].clone().requires_grad_(True)
        fn: Callable[..., Any] = lambda img: tuple(net.feature(img))  # noqa: E731
        assert torch.autograd.gradcheck(fn, (x,), fast_mode=True), name
        return
    slot = _slot(kind)
    for s, (args, ctx) in enumerate(capture(net, slot, batch)):
        comp = _stage_component(net, slot, s)
        # gradcheck perturbs by a fixed step, so inputs are checked in units of their own
        # scale (some volumes are ~1e-10 at a random init): d/dx' f(x' * r) with x' = x / r
        scales = [float(a.detach().abs().max()) or 1.0 for a in args]
        inputs = tuple((a.detach() / r).clone().requires_grad_(True) for a, r in zip(args, scales))

        def fn(
            *xs: Tensor, comp: Any = comp, ctx: StageContext = ctx, scales: list[float] = scales
        ) -> Any:
            out = comp(*(x * r for x, r in zip(xs, scales)), ctx)
            return out.volume if hasattr(out, "volume") else out

        assert torch.autograd.gradcheck(fn, inputs, fast_mode=True, atol=1e-5, rtol=1e-4), (
            f"{name}: gradcheck failed at stage {s + 1}"
        )


def _result(out: Any) -> Tensor:
    return out.volume if hasattr(out, "volume") else out


def check_grad_paths(name: str, registry: Registry | None = None) -> None:
    kind = _require(check_grad_paths, name, registry)
    net = tiny_network(name, registry, dtype=torch.float64).eval()
    batch = mixed_batch(dtype=torch.float64)

    def both_paths(fn: Callable[..., Any], args: Sequence[Tensor]) -> tuple[Any, Any]:
        with torch.no_grad():
            plain = fn(*(a.detach().clone() for a in args))
        with torch.enable_grad():
            tracked = fn(*(a.detach().clone().requires_grad_(True) for a in args))
        return plain, tracked

    if kind == ComponentKind.FEATURE_EXTRACTOR:
        plain, tracked = both_paths(net.feature, [batch.images[:, 0]])
        for s, (p, t) in enumerate(zip(plain, tracked)):
            assert t.requires_grad, f"{name}: level {s + 1} carries no gradient"
            torch.testing.assert_close(
                p,
                t.detach(),
                rtol=1e-9,
                atol=1e-10,
                msg=_explain(f"{name}: level {s + 1} differs with autograd on"),
            )
        return
    slot = _slot(kind)
    for s, (args, ctx) in enumerate(capture(net, slot, batch)):
        comp = _stage_component(net, slot, s)
        plain, tracked = both_paths(lambda *xs, comp=comp, ctx=ctx: _result(comp(*xs, ctx)), args)
        assert tracked.requires_grad, f"{name}: stage {s + 1} output carries no gradient"
        torch.testing.assert_close(
            plain,
            tracked.detach(),
            rtol=1e-9,
            atol=1e-12,
            msg=_explain(f"{name}: stage {s + 1} differs with autograd on"),
        )


def _permuted_context(ctx: StageContext, order: Sequence[int]) -> StageContext:
    views = torch.tensor([0, *[i + 1 for i in order]])
    return replace(
        ctx,
        images=ctx.images[:, views],
        intrinsics=ctx.intrinsics[:, views],
        cam_from_world=ctx.cam_from_world[:, views],
    )


def check_source_permutation(name: str, registry: Registry | None = None) -> None:
    _require(check_source_permutation, name, registry)
    net = tiny_network(name, registry, dtype=torch.float64).eval()
    batch = mixed_batch(num_views=4, dtype=torch.float64)
    for s, ((ref, warped), ctx) in enumerate(capture(net, "aggregator", batch)):
        comp = net.aggregators[s]
        with torch.no_grad():
            base = comp(ref, warped, ctx)
            for order in ([2, 0, 1], [1, 2, 0], [0, 2, 1]):
                perm = comp(ref, warped[:, order], _permuted_context(ctx, order))
                torch.testing.assert_close(
                    perm.volume,
                    base.volume,
                    rtol=1e-9,
                    atol=1e-12,
                    msg=f"{name}: stage {s + 1} depends on the source order",
                )


def check_streamed_sources(name: str, registry: Registry | None = None) -> None:
    _require(check_streamed_sources, name, registry)
    net = tiny_network(name, registry, dtype=torch.float64).eval()
    batch = mixed_batch(num_views=4, dtype=torch.float64)
    if not getattr(_entry(name, registry or get_registry()).cls, "streams_sources", False):
        given = [args[1] for args, _ in capture(net, "aggregator", batch, whole=False)]
        assert given and all(isinstance(w, Tensor) for w in given), (
            f"{name}: does not set streams_sources, yet was handed the sources one at a time"
        )
        return
    for s, ((ref, warped), ctx) in enumerate(capture(net, "aggregator", batch)):
        comp = net.aggregators[s]
        with torch.no_grad():
            whole = comp(ref, warped, ctx)
            streamed = comp(ref, _Sources(warped), ctx)
        for part in ("volume", "shared"):
            a, b = getattr(whole, part), getattr(streamed, part)
            same = (a is None) == (b is None) and (a is None or torch.equal(a, b))
            assert same, f"{name}: stage {s + 1} {part} differs when the sources come one at a time"


def check_responds_to_sources(name: str, registry: Registry | None = None) -> None:
    _require(check_responds_to_sources, name, registry)
    net = tiny_network(name, registry, dtype=torch.float64).eval()
    batch = mixed_batch(dtype=torch.float64)
    for s, ((ref, warped), ctx) in enumerate(capture(net, "aggregator", batch)):
        comp = net.aggregators[s]
        moved = warped.clone()
        # sample 1's first source at the wrong depth: its planes shifted by one
        moved[1, 0] = warped[1, 0].roll(1, dims=1)
        with torch.no_grad():
            base = comp(ref, warped, ctx).volume
            other = comp(ref, moved, ctx).volume
        change = (other[1] - base[1]).abs().max()
        scale = base[1].abs().max()
        assert change > 1e-6 * scale, (
            f"{name}: stage {s + 1} cost does not change when a source moves to the wrong "
            f"depth (largest change {float(change):.3g}, cost scale {float(scale):.3g})"
        )
        torch.testing.assert_close(
            other[0],
            base[0],
            rtol=1e-12,
            atol=1e-15,
            msg=f"{name}: stage {s + 1} cost of sample 0 depends on sample 1's sources",
        )


#: Pixels nearer than this many ``size_multiple`` to a border are not compared by
#: :func:`check_translation_equivariance` (a bound on the regularizer's receptive radius).
EQUIVARIANCE_MARGIN = 10


def _rolled(value: Any, shift: int) -> Any:
    """Every tensor of a stage output rolled by ``shift`` along its last two axes."""
    if isinstance(value, Tensor):
        return value.roll((shift, shift), dims=(-2, -1))
    if isinstance(value, dict):
        return {k: _rolled(v, shift) for k, v in value.items()}
    return value


def check_translation_equivariance(name: str, registry: Registry | None = None) -> None:
    _require(check_translation_equivariance, name, registry)
    net = tiny_network(name, registry, dtype=torch.float64).eval()
    last = net.num_stages - 1
    reg: Any = net.regularizers[last]
    step = int(reg.size_multiple)
    margin = EQUIVARIANCE_MARGIN * step
    side = 2 * margin + 4 * step  # stage pixels at the finest stage
    stride = net.strides[last]
    batch = mixed_batch(dtype=torch.float64, size=(side * stride, side * stride))
    (cost,), ctx = capture(net, "regularizer", batch)[last]
    shift = step
    prev_stride = net.strides[last - 1] if last else stride
    assert (shift * stride) % prev_stride == 0, "the previous stage cannot be shifted"
    previous = ctx.previous
    if previous is not None:
        previous = replace(
            previous,
            **{f: _rolled(getattr(previous, f), shift * stride // prev_stride)
               for f in ("depth", "confidence", "prob", "hypotheses", "cost", "logits", "extras")},
        )  # fmt: skip
    moved = replace(ctx, images=_rolled(ctx.images, shift * stride), previous=previous)
    with torch.no_grad():
        base = reg(cost, ctx)
        other = reg(_rolled(cost, shift), moved)
    keep = slice(margin, side - margin - shift)
    keep_moved = slice(margin + shift, side - margin)
    torch.testing.assert_close(
        other[..., keep_moved, keep_moved],
        base[..., keep, keep],
        rtol=1e-9,
        atol=1e-12,
        msg=_explain(
            f"{name}: shifting the cost volume by {shift} pixels (its size multiple) does not "
            f"shift the logits by as much, {margin} pixels or more from the borders"
        ),
    )


def check_hypotheses(name: str, registry: Registry | None = None) -> None:
    _require(check_hypotheses, name, registry)
    net = tiny_network(name, registry, dtype=torch.float64).eval()
    batch = mixed_batch(dtype=torch.float64)
    with torch.no_grad():
        out = net(batch)
        other = net(replace(batch, images=batch.images.flip(-1).roll(5, -2)))
    for s, stage in enumerate(out.stages):
        assert torch.isfinite(stage.hypotheses).all() and (stage.hypotheses > 0).all(), (
            f"{name}: stage {s + 1} hypotheses are not finite positive depths"
        )
        for b in range(batch.batch_size):
            diff = stage.hypotheses[b, 1:] - stage.hypotheses[b, :-1]
            assert (diff > 0).all() or (diff < 0).all(), (
                f"{name}: stage {s + 1} hypotheses are not strictly monotonic along D"
            )
    first = out.stages[0].hypotheses
    torch.testing.assert_close(
        first,
        first[:, :, :1, :1].expand_as(first),
        rtol=0,
        atol=0,
        msg=f"{name}: first-stage hypotheses differ between pixels",
    )
    torch.testing.assert_close(
        other.stages[0].hypotheses,
        first,
        rtol=0,
        atol=0,
        msg=f"{name}: first-stage hypotheses depend on the images",
    )
    near, far = batch.depth_range[:, 0], batch.depth_range[:, 1]
    tol = 1e-9 * far[:, None, None, None]
    inside = (first >= near[:, None, None, None] - tol) & (first <= far[:, None, None, None] + tol)
    assert inside.all(), f"{name}: first-stage hypotheses leave the depth range"
    low, high = first.amin(1)[:, 0, 0], first.amax(1)[:, 0, 0]
    torch.testing.assert_close(
        torch.stack([low, high], 1),
        batch.depth_range,
        rtol=1e-9,
        atol=0,
        msg=f"{name}: the extreme first-stage planes are not each sample's near and far",
    )


def check_features(name: str, registry: Registry | None = None) -> None:
    _require(check_features, name, registry)
    net = tiny_network(name, registry).eval()
    extractor = net.feature
    info = extractor.feature_info
    assert len(info) == net.num_stages, (
        f"{name}: declares {len(info)} levels for {net.num_stages} stages"
    )
    strides = [i.stride for i in info]
    assert all(a > b for a, b in itertools.pairwise(strides)), (
        f"{name}: declared strides {strides} are not coarse to fine"
    )
    m = extractor.size_multiple
    assert all(m % st == 0 for st in strides), (
        f"{name}: size_multiple {m} is not a multiple of every stride {strides}"
    )
    gen = torch.Generator().manual_seed(1)
    for rows, cols in ((2, 3), (3, 1)):
        H, W = m * rows, m * cols
        with torch.no_grad():
            feats = extractor(torch.rand(2, 3, H, W, generator=gen))
        assert len(feats) == len(info), f"{name}: {len(feats)} maps for {len(info)} levels"
        for level, (f, i) in enumerate(zip(feats, info)):
            want = (2, i.channels, H // i.stride, W // i.stride)
            assert tuple(f.shape) == want, (
                f"{name}: level {level + 1} of a {H}x{W} input is {tuple(f.shape)}, declared {want}"
            )


_STAGE = {ComponentKind.COST_AGGREGATOR, ComponentKind.REGULARIZER}
_LEARNED = _STAGE | {ComponentKind.FEATURE_EXTRACTOR}
_ALL = _LEARNED | {ComponentKind.DEPTH_SAMPLER}

#: The component kinds each check applies to (a sampler's hypotheses are geometry: they
#: carry no gradient by contract, so the gradient checks do not apply to samplers).
APPLIES_TO: dict[str, frozenset[ComponentKind]] = {
    "check_contract": frozenset(_ALL),
    "check_batch_independence": frozenset(_ALL),
    "check_gradients": frozenset(_LEARNED),
    "check_grad_paths": frozenset(_LEARNED),
    "check_source_permutation": frozenset({ComponentKind.COST_AGGREGATOR}),
    "check_streamed_sources": frozenset({ComponentKind.COST_AGGREGATOR}),
    "check_responds_to_sources": frozenset({ComponentKind.COST_AGGREGATOR}),
    "check_translation_equivariance": frozenset({ComponentKind.REGULARIZER}),
    "check_hypotheses": frozenset({ComponentKind.DEPTH_SAMPLER}),
    "check_features": frozenset({ComponentKind.FEATURE_EXTRACTOR}),
}

STAGE_CHECKS: list[Callable[..., None]] = [
    check_contract,
    check_batch_independence,
    check_gradients,
    check_grad_paths,
    check_source_permutation,
    check_streamed_sources,
    check_responds_to_sources,
    check_translation_equivariance,
    check_hypotheses,
    check_features,
]
"""Every check; :func:`cases` pairs each component with those that apply to it."""


def applies(check: Callable[..., None], kind: ComponentKind | str) -> bool:
    """Whether ``check`` applies to components of ``kind``."""
    return ComponentKind(kind) in APPLIES_TO[check.__name__]


def cases(
    kind: ComponentKind | str | None = None,
    *,
    distribution: str | None = None,
    registry: Registry | None = None,
) -> list[tuple[str, Callable[..., None]]]:
    """``(name, check)`` for every registered stage component (optionally of one kind or
    distribution) and every check that applies to its kind."""
    registry = registry or get_registry()
    out: list[tuple[str, Callable[..., None]]] = []
    for name in component_names(kind, distribution=distribution, registry=registry):
        entry_kind = _entry(name, registry).kind
        out.extend((name, c) for c in STAGE_CHECKS if applies(c, entry_kind))
    return out


def case_id(value: Any) -> str:
    """A readable pytest id for a :func:`cases` item (names as they are, checks by name)."""
    return value if isinstance(value, str) else getattr(value, "__name__", str(value))
