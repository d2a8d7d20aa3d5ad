"""The vectorised consistency check against the per-source loop, and its invariants."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mvskit.fusion import (
    ConsistencyLevels,
    DynamicDTUFuser,
    DynamicTnTFuser,
    PairCameras,
    PcdFuser,
    check_consistency,
    dynamic_levels,
)
from mvskit.fusion.loop import REMAP_MODE, loop_fuse_view
from mvskit.fusion.synthetic import synthetic_scene


def _loop(fuser, views, ref):
    view = views[ref]
    srcs = [
        (views[s].depth.numpy(), views[s].K.numpy(), views[s].cam_from_world.numpy())
        for s in view.sources
    ]
    keep = getattr(fuser.config, "keep_confident", None)
    return loop_fuse_view(
        view.depth.numpy(),
        view.K.numpy(),
        view.cam_from_world.numpy(),
        fuser.confidence(view, "v").numpy(),
        view.image.numpy(),
        srcs,
        fuser.levels(len(srcs)),
        fuser.confidence_threshold(),
        zero_z=fuser.zero_z,
        keep_confident=keep,
    )


@pytest.mark.parametrize(
    "make",
    [
        lambda: DynamicDTUFuser(DynamicDTUFuser.Config(conf=0.4)),
        lambda: DynamicTnTFuser(DynamicTnTFuser.Config(scene="Family")),
        lambda: PcdFuser(PcdFuser.Config(min_views=2, chunk_pixels=1024)),
        lambda: DynamicDTUFuser(DynamicDTUFuser.Config(full_masks=True)),
    ],
)
@pytest.mark.parametrize("rig", [(5, 40, 56, 4, 0), (4, 23, 37, 3, 1)])
def test_vectorised_equals_per_source_loop(make, rig) -> None:
    V, H, W, S, seed = rig
    views = synthetic_scene(V, H, W, num_sources=S, seed=seed).views
    fuser = make()
    fuser.config = fuser.config.model_copy(update={"remap": REMAP_MODE})  # the loop's cv2
    for ref in range(V):
        got = fuser.fuse_reference(views, ref)
        want = _loop(fuser, views, ref)
        photo = got.photo_mask.numpy() | fuser.config.full_masks
        assert np.array_equal(got.geo_mask.numpy() & photo, want.geo_mask & photo)
        assert not (got.geo_mask.numpy() & ~photo).any()
        assert np.array_equal(got.final_mask.numpy(), want.final_mask)
        assert got.final_mask.sum() > 0
        assert np.abs(got.points.xyz.numpy() - want.xyz).max() <= 1e-3


def test_identical_source_agrees_everywhere() -> None:
    view = synthetic_scene(2, 12, 16, seed=0).views[0]
    cams = PairCameras.build(view.K, view.cam_from_world, view.K[None], view.cam_from_world[None])
    levels = ConsistencyLevels((1.0,), (0.01,), (1,))
    res = check_consistency(view.depth, view.depth[None], cams, levels)
    valid = view.depth > 0
    assert torch.equal(res.geo_mask, valid)
    fused = res.fused_depth(view.depth)
    assert torch.allclose(fused[valid], view.depth[valid].double(), rtol=1e-6)
    assert torch.equal(res.num_consistent, valid.long())


def test_levels_follow_the_official_expressions() -> None:
    log = dynamic_levels(1, 10, 0.5, 0.001, "log")
    assert log.pixel == tuple(i * 0.5 for i in range(1, 11))
    assert log.relative[0] == pytest.approx(np.log10(1.05) / 1000)
    assert log.relative[9] == pytest.approx(0.001)
    assert log.min_views == tuple(range(1, 11))
    lin = dynamic_levels(3, 10, 0.25, 1 / 1600, "linear")
    assert lin.relative == tuple(i / 1600 for i in range(3, 11)) or lin.relative == tuple(
        i * (1 / 1600) for i in range(3, 11)
    )
    with pytest.raises(ValueError, match="must not decrease"):
        ConsistencyLevels((1.0, 0.5), (0.1, 0.2), (1, 2))
    with pytest.raises(ValueError, match="equally many"):
        ConsistencyLevels((1.0,), (0.1, 0.2), (1,))


def test_pinhole_intrinsics_are_required() -> None:
    K = torch.eye(3)
    K[2, 0] = 0.1
    with pytest.raises(ValueError, match="last row 0 0 1"):
        PairCameras.build(K, torch.eye(4), torch.eye(3)[None], torch.eye(4)[None])


def test_worker_threads_give_identical_results() -> None:
    views = synthetic_scene(4, 30, 44, seed=5).views
    one = DynamicDTUFuser(DynamicDTUFuser.Config(chunk_pixels=2048, threads=1))
    two = DynamicDTUFuser(DynamicDTUFuser.Config(chunk_pixels=2048, threads=2))
    a, b = one.fuse_reference(views, 1), two.fuse_reference(views, 1)
    assert torch.equal(a.final_mask, b.final_mask) and torch.equal(a.pass_level, b.pass_level)
    assert torch.equal(a.points.xyz, b.points.xyz)
