"""Conformance checks every registered component must pass.

Each stage component is checked inside a tiny cascade network in which it replaces the
component of its slot (the rest: ``mvskit.fpn`` with base width 8, ``mvskit.inverse_depth``,
``mvskit.group_correlation``, ``mvskit.reg2d``), so it receives real contexts, previous
stages and sizes from assembly. A component may set ``Component.test_config`` (settings
for such a tiny instance) when its defaults do not fit.

Checks (each a function ``check_*(name, registry=None)`` raising ``AssertionError``):

- :func:`check_contract`: assembles, runs in eval and train mode, and every output has the
  documented shape; declared channels and strides match what the extractor produces.
- :func:`check_batch_independence`: in eval mode a sample's outputs do not depend on the
  other samples of the batch.
- :func:`check_gradients`: float64 ``gradcheck`` (fast mode) of the component on the inputs
  it received in the network.
- :func:`check_source_permutation`: aggregators are invariant to the order of the sources.
- :func:`check_hypotheses`: samplers are strictly monotonic along D, and inside the depth
  range at the first stage.

Use them from a plugin's own tests::

    from mvskit.testing import conformance

    @pytest.mark.parametrize("name", conformance.component_names(distribution="my-plugin"))
    @pytest.mark.parametrize("check", conformance.STAGE_CHECKS)
    def test_conformance(name, check):
        check(name)
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import torch
from torch import Tensor

from mvskit.geometry.camera import invert_rigid
from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.records import MVSBatch, StageContext
from mvskit.kernel.registry import Registry, get_registry
from mvskit.kernel.slots import SLOTS, slot_of
from mvskit.network import CascadeMVSNet

BASE_MODEL: dict[str, Any] = {
    "num_stages": 4,
    "feature": {"type": "mvskit.fpn", "base_channels": 8},
    "sampler": {"type": "mvskit.inverse_depth", "num_hypotheses": [4, 4, 3, 3]},
    "aggregator": {"type": "mvskit.group_correlation", "groups": [8, 8, 4, 4]},
    "regularizer": {"type": "mvskit.reg2d", "base_channels": 4},
}

IMAGE_SIZE = (64, 64)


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


def tiny_batch(
    batch_size: int = 2, num_views: int = 3, dtype: torch.dtype = torch.float32, seed: int = 0
) -> MVSBatch:
    """A random but geometrically sensible batch: sources orbit a point 600 units ahead."""
    gen = torch.Generator().manual_seed(seed)
    H, W = IMAGE_SIZE
    K = torch.tensor([[80.0, 0, (W - 1) / 2], [0, 80.0, (H - 1) / 2], [0, 0, 1]])
    poses = []
    for v in range(num_views):
        angle = torch.tensor(0.06 * v * (-1) ** v)
        c, s = torch.cos(angle), torch.sin(angle)
        R = torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        target = torch.tensor([0.0, 0, 600])
        ref_from_cam = torch.eye(4)
        ref_from_cam[:3, :3] = R
        ref_from_cam[:3, 3] = target - R @ target
        poses.append(invert_rigid(ref_from_cam))
    E = torch.stack(poses)
    return MVSBatch(
        images=torch.rand(batch_size, num_views, 3, H, W, generator=gen),
        intrinsics=K.expand(batch_size, num_views, 3, 3).clone(),
        cam_from_world=E.expand(batch_size, num_views, 4, 4).clone(),
        depth_range=torch.tensor([[400.0, 900.0]]).expand(batch_size, 2).clone(),
    ).to(dtype=dtype)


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


def capture(net: CascadeMVSNet, slot: str, batch: MVSBatch) -> list[tuple[tuple, StageContext]]:
    """The positional inputs each stage's ``slot`` component received in one forward."""
    seen: list[tuple[tuple, StageContext]] = []
    hooks = []
    for s in range(net.num_stages):
        comp = _stage_component(net, slot, s)

        def hook(_m: Any, args: tuple) -> None:
            ctx = next(a for a in args if isinstance(a, StageContext))
            seen.append((tuple(a for a in args if not isinstance(a, StageContext)), ctx))

        hooks.append(comp.register_forward_pre_hook(hook))
    try:
        with torch.no_grad():
            net(batch)
    finally:
        for h in hooks:
            h.remove()
    return seen


def check_contract(name: str, registry: Registry | None = None) -> None:
    net = tiny_network(name, registry)
    batch = tiny_batch()
    H, W = batch.image_size
    for train in (False, True):
        net.train(train)
        out = net(batch)
        assert out.depth.shape == (2, H, W), f"{name}: final depth {tuple(out.depth.shape)}"
        assert out.confidence.shape == (2, H, W)
        for s, (stage, stride) in enumerate(zip(out.stages, net.strides)):
            h, w = H // stride, W // stride
            D = net.samplers[s].num_hypotheses
            where = f"{name} ({'train' if train else 'eval'}), stage {s + 1}"
            assert stage.hypotheses.shape == (2, D, h, w), f"{where}: hypotheses"
            assert stage.prob.shape == (2, D, h, w), f"{where}: prob"
            assert stage.depth.shape == (2, h, w) and stage.confidence.shape == (2, h, w)
            assert torch.isfinite(stage.prob).all(), f"{where}: non-finite probabilities"
            torch.testing.assert_close(stage.prob.sum(1), torch.ones(2, h, w))
            agg, sampler, reg = (
                _stage_component(net, slot, s) for slot in ("aggregator", "sampler", "regularizer")
            )
            spec = agg.cost_spec
            if spec is not None:
                assert stage.cost is not None and stage.cost.shape == (
                    2,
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


def check_batch_independence(name: str, registry: Registry | None = None) -> None:
    net = tiny_network(name, registry).eval()
    batch = tiny_batch()
    # sample 1 gets other images, cameras and depth range; sample 0 must not notice
    other = replace(
        batch,
        images=batch.images.clone(),
        intrinsics=batch.intrinsics.clone(),
        cam_from_world=batch.cam_from_world.clone(),
        depth_range=batch.depth_range.clone(),
    )
    other.images[1] = torch.rand_like(other.images[1])
    other.intrinsics[1, :, :2, :2] *= 1.1
    other.cam_from_world[1, :, :3, 3] += torch.tensor([5.0, -3.0, 20.0], dtype=batch.images.dtype)
    other.depth_range[1] = torch.tensor([100.0, 2000.0], dtype=batch.images.dtype)
    with torch.no_grad():
        a, b = net(batch), net(other)
    for s, (x, y) in enumerate(zip(a.stages, b.stages)):
        torch.testing.assert_close(
            x.prob[0],
            y.prob[0],
            rtol=1e-5,
            atol=1e-6,
            msg=f"{name}: stage {s + 1} sample 0 depends on sample 1",
        )
        for what in ("hypotheses", "depth"):
            torch.testing.assert_close(
                getattr(x, what)[0],
                getattr(y, what)[0],
                msg=f"{name}: stage {s + 1} {what} of sample 0 depend on sample 1",
            )


def check_gradients(name: str, registry: Registry | None = None) -> None:
    registry = registry or get_registry()
    kind = _entry(name, registry).kind
    net = tiny_network(name, registry, dtype=torch.float64).eval()
    batch = tiny_batch(batch_size=1, dtype=torch.float64)
    if kind == ComponentKind.FEATURE_EXTRACTOR:
        x = batch.images[:, 0, :, :16, :16].clone().requires_grad_(True)
        fn: Callable[..., Any] = lambda img: tuple(net.feature(img))  # noqa: E731
        assert torch.autograd.gradcheck(fn, (x,), fast_mode=True), name
        return
    if kind == ComponentKind.DEPTH_SAMPLER:
        return  # hypotheses are geometry: they carry no gradient by contract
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


def _permuted_context(ctx: StageContext, order: Sequence[int]) -> StageContext:
    views = torch.tensor([0, *[i + 1 for i in order]])
    return replace(
        ctx,
        images=ctx.images[:, views],
        intrinsics=ctx.intrinsics[:, views],
        cam_from_world=ctx.cam_from_world[:, views],
    )


def check_source_permutation(name: str, registry: Registry | None = None) -> None:
    registry = registry or get_registry()
    if _entry(name, registry).kind != ComponentKind.COST_AGGREGATOR:
        return
    net = tiny_network(name, registry, dtype=torch.float64).eval()
    batch = tiny_batch(num_views=4, dtype=torch.float64)
    for s, ((ref, warped), ctx) in enumerate(capture(net, "aggregator", batch)):
        comp = net.aggregators[s]
        with torch.no_grad():
            base = comp(ref, warped, ctx)
            order = [2, 0, 1]
            perm = comp(ref, warped[:, order], _permuted_context(ctx, order))
        torch.testing.assert_close(
            perm.volume,
            base.volume,
            rtol=1e-9,
            atol=1e-12,
            msg=f"{name}: stage {s + 1} depends on the source order",
        )


def check_hypotheses(name: str, registry: Registry | None = None) -> None:
    registry = registry or get_registry()
    if _entry(name, registry).kind != ComponentKind.DEPTH_SAMPLER:
        return
    net = tiny_network(name, registry).eval()
    batch = tiny_batch()
    with torch.no_grad():
        out = net(batch)
    for s, stage in enumerate(out.stages):
        diff = stage.hypotheses[:, 1:] - stage.hypotheses[:, :-1]
        assert (diff > 0).all() or (diff < 0).all(), (
            f"{name}: stage {s + 1} hypotheses are not strictly monotonic along D"
        )
    first = out.stages[0].hypotheses
    near, far = batch.depth_range[:, :1, None, None], batch.depth_range[:, 1:, None, None]
    tol = 1e-5 * far
    assert ((first >= near - tol) & (first <= far + tol)).all(), (
        f"{name}: first-stage hypotheses leave the depth range"
    )


STAGE_CHECKS: list[Callable[..., None]] = [
    check_contract,
    check_batch_independence,
    check_gradients,
    check_source_permutation,
    check_hypotheses,
]
