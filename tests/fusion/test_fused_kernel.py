"""The compiled consistency loop gives the tensor path's results, to the bit.

Every output of :func:`check_consistency` (pass level, vote count, float32 depth sum and
the mask) is compared between ``kernel="fused"`` and ``kernel="tensor"`` on rendered
scenes, on adversarial depth maps (NaN, infinite, zero and negative depths, far and
behind-camera projections) and on random cameras, for both OpenCV numerics, with and
without the zero-z guard and for level schedules the packed vote counter cannot take.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import mvskit.fusion as fusion
from mvskit.fusion import ConsistencyLevels, PairCameras, check_consistency, dynamic_levels
from mvskit.fusion.remap import PaddedImages
from mvskit.fusion.synthetic import synthetic_scene


def _both(ref, src, cams, levels, **kw):
    a = check_consistency(ref, src, cams, levels, kernel="tensor", **kw)
    b = check_consistency(ref, src, cams, levels, kernel="fused", **kw)
    return a, b


def _assert_same(a, b) -> None:
    assert torch.equal(a.pass_level, b.pass_level)
    assert torch.equal(a.geo_mask, b.geo_mask)
    assert torch.equal(a.num_consistent, b.num_consistent)
    # bit patterns: NaN and signed zeros compared too
    assert torch.equal(a.depth_sum.view(torch.int32), b.depth_sum.view(torch.int32))


def _rig(V: int, H: int, W: int, S: int, seed: int, ref: int = 0):
    views = synthetic_scene(V, H, W, num_sources=S, seed=seed).views
    view = views[ref]
    srcs = [views[s] for s in view.sources]
    cams = PairCameras.build(
        view.K,
        view.cam_from_world,
        torch.stack([s.K for s in srcs]),
        torch.stack([s.cam_from_world for s in srcs]),
    )
    return view, torch.stack([s.depth for s in srcs]), cams


LEVELS = {
    "dtu log": dynamic_levels(1, 10, 0.5, 0.001, "log"),
    "linear from 3": dynamic_levels(3, 10, 0.25, 1 / 1600, "linear"),
    "one level": ConsistencyLevels((1.0,), (0.01,), (2,)),
    # min_views 0 passes everywhere; more than the sources never passes
    "unreachable and free": ConsistencyLevels((0.3, 1.0, 2.0), (0.001, 0.002, 0.01), (0, 9, 40)),
}


@pytest.mark.parametrize("remap", ["opencv5", "opencv4"])
@pytest.mark.parametrize("levels", list(LEVELS), ids=list(LEVELS))
@pytest.mark.parametrize("rig", [(5, 40, 56, 4, 0), (6, 23, 37, 5, 1)])
def test_fused_equals_tensor_on_rendered_scenes(remap, levels, rig) -> None:
    view, src, cams = _rig(*rig)
    for zero_z in (1e-5, None):
        a, b = _both(view.depth, src, cams, LEVELS[levels], remap=remap, zero_z=zero_z)
        _assert_same(a, b)
    assert a.geo_mask.any()


def test_fused_equals_tensor_with_many_sources_and_a_pixel_mask() -> None:
    # 16 sources: the tensor path's packed counter gives way to its histogram
    view, src, cams = _rig(17, 20, 24, 16, 3)
    pixels = view.confidence > 0.5
    levels = LEVELS["dtu log"]
    a, b = _both(view.depth, src, cams, levels, pixels=pixels, chunk_pixels=1 << 12)
    _assert_same(a, b)
    unchecked = b.pass_level[~pixels]
    assert not b.geo_mask[~pixels].any() and bool((unchecked == len(levels)).all())


def test_fused_equals_tensor_on_adversarial_depths() -> None:
    view, src, cams = _rig(5, 24, 32, 4, 2)
    ref = view.depth.clone()
    ref[0, :6] = torch.tensor([math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0])
    ref[1, :3] = torch.tensor([1e-30, 1e30, 3.4e38])
    src = src.clone()
    src[0, 5:9, 5:9] = math.nan
    src[1, :, :4] = math.inf
    src[2, 3:6] = 0.0
    src[3, 10:12] = -2.0
    for remap in ("opencv5", "opencv4"):
        for zero_z in (1e-5, None):
            a, b = _both(ref, src, cams, LEVELS["dtu log"], remap=remap, zero_z=zero_z)
            _assert_same(a, b)


def test_fused_equals_tensor_where_a_reprojected_z_is_exactly_zero() -> None:
    # the source sits at x = 1 looking back at the reference centre (exact rotation); its
    # depth 0 everywhere sends every back-projected point to its centre, whose reference
    # z is exactly 0. With a level that 1e7 pixels and a relative error of 1 pass, only the
    # zero-z guard (p / 1e-5 finite, not infinite) lets sources be consistent, and the
    # reference pixels of depth 0 get a 0 / 0 relative error (NaN, never consistent).
    K = torch.tensor([[20.0, 0, 8], [0, 20.0, 6], [0, 0, 1]])
    Es = torch.eye(4)
    Es[:3, :3] = torch.tensor([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    Es[:3, 3] = torch.tensor([0.0, 0, 1])
    cams = PairCameras.build(K, torch.eye(4), K[None], Es[None])
    ref = torch.full((12, 16), 2.0)
    ref[:2] = 0.0
    src = torch.zeros(1, 12, 16)
    levels = ConsistencyLevels((1e7,), (2.0,), (1,))
    results = {}
    for zero_z in (1e-5, None):
        a, b = _both(ref, src, cams, levels, zero_z=zero_z)
        _assert_same(a, b)
        results[zero_z] = b
    assert torch.equal(results[1e-5].geo_mask, ref > 0)
    assert not results[None].geo_mask.any()


def test_worker_threads_split_the_fused_loop_without_changing_it() -> None:
    view, src, cams = _rig(5, 48, 64, 4, 4)
    levels = LEVELS["dtu log"]
    one = check_consistency(view.depth, src, cams, levels, kernel="fused", workers=1)
    two = check_consistency(view.depth, src, cams, levels, kernel="fused", workers=2)
    _assert_same(one, two)


def test_fused_kernel_needs_the_cpu_and_float64() -> None:
    view, src, _ = _rig(3, 10, 12, 2, 0)
    cams32 = PairCameras.build(
        view.K, view.cam_from_world, view.K[None].repeat(2, 1, 1),
        view.cam_from_world[None].repeat(2, 1, 1), dtype=torch.float32,
    )  # fmt: skip
    with pytest.raises(ValueError, match="CPU in float64 only"):
        check_consistency(view.depth, src, cams32, LEVELS["one level"], kernel="fused")
    with pytest.raises(ValueError, match="kernel must be"):
        check_consistency(view.depth, src, cams32, LEVELS["one level"], kernel="numba")  # type: ignore[arg-type]
    # auto takes the tensor path there, and runs
    check_consistency(view.depth, src, cams32, LEVELS["one level"], kernel="auto")


@pytest.mark.parametrize("mode", ["opencv5", "opencv4"])
def test_kernel_sampling_equals_remap_bilinear(mode) -> None:
    """The kernel's tap position and blend against :func:`remap_bilinear`, at 1/64-pixel
    ties (OpenCV 4 rounds them half to even), the image edges, far and non-finite
    positions."""
    from mvskit.fusion import _fused_kernel as k
    from mvskit.fusion.remap import remap_bilinear

    H, W = 5, 7
    image = torch.rand(1, H, W, generator=torch.Generator().manual_seed(0)) + 1
    padded = PaddedImages(image)
    ticks = torch.arange(-3 * 64, (W + 3) * 64, 3, dtype=torch.float32) / 64
    special = torch.tensor([math.nan, math.inf, -math.inf, 1e30, -1e30, W - 1, W - 0.5])
    xs = torch.cat((ticks, special))
    ys = torch.cat((ticks * (H / W), special)).roll(5)
    want = remap_bilinear(padded, xs[None], ys[None], mode)[0]
    flat = padded.flat[0].numpy()
    v4 = mode == "opencv4"
    got = []
    for x, y in zip(xs.tolist(), ys.tolist()):
        base, fx, fy = k.position(np.float32(x), np.float32(y), padded.stride, H, W, v4)
        got.append(k.blend(flat, base, padded.stride, fx, fy, v4))
    assert torch.equal(torch.tensor(got, dtype=torch.float32), want)


def _camera(draw) -> tuple[torch.Tensor, torch.Tensor]:
    f = draw(st.floats(5.0, 60.0))
    cx, cy = draw(st.floats(-2.0, 20.0)), draw(st.floats(-2.0, 16.0))
    K = torch.tensor([[f, draw(st.floats(-1.0, 1.0)), cx], [0, f, cy], [0, 0, 1]])
    angle = draw(st.floats(-0.6, 0.6))
    c, s = math.cos(angle), math.sin(angle)
    E = torch.eye(4)
    E[:3, :3] = torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    E[:3, 3] = torch.tensor([draw(st.floats(-1.0, 1.0)) for _ in range(3)])
    return K, E


@st.composite
def _problems(draw):
    H, W = draw(st.integers(2, 9)), draw(st.integers(2, 11))
    S = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**31 - 1))
    g = torch.Generator().manual_seed(seed)
    ref = torch.rand(H, W, generator=g) * 4 + 0.5
    src = ref[None].repeat(S, 1, 1) + torch.randn(S, H, W, generator=g) * 0.05
    special = torch.tensor([math.nan, math.inf, 0.0, -1.0])
    for t in (ref, src):
        hit = torch.rand(t.shape, generator=g) < 0.1
        t[hit] = special[torch.randint(0, 4, (int(hit.sum()),), generator=g)]
    K, E = _camera(draw)
    cams = [_camera(draw) for _ in range(S)]
    return ref, src, K, E, torch.stack([k for k, _ in cams]), torch.stack([e for _, e in cams])


@settings(max_examples=60, deadline=None)
@given(
    problem=_problems(),
    remap=st.sampled_from(["opencv5", "opencv4"]),
    zero_z=st.sampled_from([1e-5, None]),
)
def test_fused_equals_tensor_on_random_rigs(problem, remap, zero_z) -> None:
    ref, src, K, E, Ks, Es = problem
    cams = PairCameras.build(K, E, Ks, Es)
    a, b = _both(ref, src, cams, LEVELS["dtu log"], remap=remap, zero_z=zero_z)
    _assert_same(a, b)


@pytest.mark.parametrize(
    ("kind", "options"),
    [
        ("DynamicDTUFuser", {}),  # keeps confident depths
        ("DynamicDTUFuser", {"keep_confident": None}),
        ("DynamicTnTFuser", {"scene": "Family"}),
        ("PcdFuser", {"min_views": 2}),  # no zero-z guard
        ("DynamicDTUFuser", {"full_masks": True}),
    ],
)
def test_fused_points_equal_the_tensor_path(kind, options) -> None:
    """The fused depth and back-projection loop against the tensor path's, per view."""
    views = synthetic_scene(5, 30, 44, num_sources=4, seed=6).views
    cls = getattr(fusion, kind)
    fused, tensor = (cls(cls.Config(kernel=k, **options)) for k in ("fused", "tensor"))
    for ref in (0, 3, 1):  # the fused fuser reuses its frame buffer across views
        a, b = tensor.fuse_reference(views, ref), fused.fuse_reference(views, ref)
        assert len(b.points) > 0
        assert torch.equal(a.points.xyz.view(torch.int32), b.points.xyz.view(torch.int32))
        assert torch.equal(a.points.rgb, b.points.rgb)
        assert torch.equal(a.points.view, b.points.view)
        for name in ("photo_mask", "geo_mask", "final_mask", "pass_level"):
            assert torch.equal(getattr(a, name), getattr(b, name)), name


def test_frame_buffer_is_reused_and_checked() -> None:
    maps = [torch.rand(5, 7, generator=torch.Generator().manual_seed(i)) for i in range(3)]
    fresh = PaddedImages(maps)
    buffer = torch.full((PaddedImages.buffer_size(3, 5, 7) + 9,), math.nan)
    reused = PaddedImages(maps, out=buffer)
    assert torch.equal(reused.flat, fresh.flat)
    assert reused.flat.data_ptr() == buffer.data_ptr()
    with pytest.raises(ValueError, match="too few"):
        PaddedImages(maps, out=torch.empty(PaddedImages.buffer_size(3, 5, 7) - 1))
    with pytest.raises(ValueError, match="float32 buffer"):
        PaddedImages(maps, out=torch.empty(500, dtype=torch.float64))
