"""Fusers end to end on a synthetic scene: accuracy, options, configs and bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from mvskit.fusion import DynamicDTUFuser, DynamicTnTFuser, PcdFuser, voxel_downsample
from mvskit.fusion.build import build_fuser
from mvskit.fusion.run import fuse_to_ply
from mvskit.fusion.scene import MVSNetScene
from mvskit.fusion.synthetic import SyntheticScene, write_mvsnet_scene
from mvskit.io.ply import read_ply
from mvskit.kernel.config import ConfigError, config_from_dict, dump_config
from mvskit.kernel.interfaces import ComponentKind
from mvskit.kernel.registry import Registry


def test_fused_points_lie_on_the_surface(scene: SyntheticScene) -> None:
    fuser = DynamicDTUFuser(DynamicDTUFuser.Config(conf=0.3))
    cloud = fuser.fuse(scene.views)
    assert len(cloud) > 0.3 * scene.true_depth.numel()
    err = scene.surface_distance(cloud.xyz)
    assert err.median() < 0.15  # noise is 0.1 mm; averaging reduces it
    assert (err > 3.0).float().mean() < 1e-3  # outliers (2 % of pixels) are filtered out
    assert cloud.view.unique().tolist() == list(range(len(scene.views)))
    assert cloud.rgb.dtype == torch.uint8 and cloud.xyz.dtype == torch.float32


def test_points_follow_view_then_row_major_order(scene: SyntheticScene) -> None:
    fuser = PcdFuser(PcdFuser.Config(min_views=2))
    results = list(fuser.iter_fuse(scene.views))
    cloud = fuser.fuse(scene.views)
    assert torch.equal(cloud.xyz, torch.cat([r.points.xyz for r in results]))
    first = results[0]
    ys, xs = torch.nonzero(first.final_mask, as_tuple=True)
    assert torch.equal(first.points.rgb, scene.views[0].image[ys, xs])


def test_voxel_size_averages_in_voxels(scene: SyntheticScene) -> None:
    plain = DynamicDTUFuser(DynamicDTUFuser.Config()).fuse(scene.views)
    cfg = DynamicDTUFuser.Config(voxel_size=2.0)
    down = DynamicDTUFuser(cfg).fuse(scene.views)
    assert 0 < len(down) < len(plain)
    again = voxel_downsample(plain, 2.0)
    assert torch.allclose(down.xyz, again.xyz) and torch.equal(down.rgb, again.rgb)
    keys = torch.floor(down.xyz.double() / 2.0)
    assert len(keys.unique(dim=0)) == len(down)


def test_float32_precision_is_close_to_float64(scene: SyntheticScene) -> None:
    f64 = DynamicDTUFuser(DynamicDTUFuser.Config()).fuse_reference(scene.views, 1)
    f32 = DynamicDTUFuser(DynamicDTUFuser.Config(precision="float32")).fuse_reference(
        scene.views, 1
    )
    differ = (f64.final_mask != f32.final_mask).float().mean()
    assert differ < 0.01


def test_tnt_scene_presets_and_overrides() -> None:
    horse = build_fuser("mvskit.dynamic_tnt", ["scene=Horse"])
    c = horse.config
    assert (c.start_level, c.conf, c.dist_base, c.rel_diff_base) == (2, 0.2, 0.5, 0.001)
    tuned = build_fuser({"type": "mvskit.dynamic_tnt", "scene": "Train", "conf": 0.5})
    assert tuned.config.conf == 0.5 and tuned.config.start_level == 3
    assert build_fuser("mvskit.dynamic_tnt", ["scene=Lighthouse"]).config.confidence == "last_stage"
    free = build_fuser("mvskit.dynamic_tnt", ["conf=0.3"]).config
    assert (free.start_level, free.dist_base) == (2, 0.25)
    with pytest.raises(ConfigError, match="known scenes"):
        build_fuser("mvskit.dynamic_tnt", ["scene=Hors"])
    with pytest.raises(ConfigError, match="needs a scene"):
        build_fuser("mvskit.dynamic_tnt")


def test_tnt_confidence_sources(scene: SyntheticScene) -> None:
    view = scene.views[0]
    stages = torch.stack(
        [view.confidence, view.confidence.sqrt(), torch.ones_like(view.confidence)]
    )
    staged = dataclasses.replace(view, stage_confidences=stages)
    fuser = DynamicTnTFuser(DynamicTnTFuser.Config(conf=0.2, confidence="stage_product"))
    product = fuser.confidence(staged, "v")
    assert torch.equal(product, (stages[0] * stages[1]) * stages[2])
    with pytest.raises(ValueError, match="stage_product"):
        fuser.confidence(view, "view 0")
    auto = DynamicTnTFuser(DynamicTnTFuser.Config(conf=0.2))
    assert torch.equal(auto.confidence(view, "v"), view.confidence)
    assert torch.equal(auto.confidence(staged, "v"), product)
    last = DynamicTnTFuser(DynamicTnTFuser.Config(conf=0.2, confidence="last_stage"))
    assert torch.equal(last.confidence(staged, "v"), stages[-1])


def test_dtu_override_keeps_the_raw_depth_where_confident(scene: SyntheticScene) -> None:
    on = DynamicDTUFuser(DynamicDTUFuser.Config(keep_confident=0.5)).fuse_reference(scene.views, 2)
    off = DynamicDTUFuser(DynamicDTUFuser.Config(keep_confident=None)).fuse_reference(
        scene.views, 2
    )
    assert torch.equal(on.final_mask, off.final_mask)
    assert not torch.equal(on.points.xyz, off.points.xyz)


def test_fusers_are_registered_and_fit_the_fusion_slot(registry: Registry) -> None:
    for name in ("mvskit.dynamic_dtu", "mvskit.dynamic_tnt", "mvskit.pcd"):
        assert registry.get(ComponentKind.FUSER, name).cls.component_name() == name
    cfg = config_from_dict(
        {
            "model": {
                "feature": "mvskit.fpn",
                "sampler": "mvskit.linear_depth",
                "aggregator": "mvskit.group_correlation",
                "regularizer": "mvskit.reg2d",
            },
            "fusion": {"type": "mvskit.dynamic_tnt", "scene": "Horse"},
        }
    )
    assert cfg.fusion is not None and cfg.fusion.config().conf == 0.2
    assert config_from_dict(dump_config(cfg)) == cfg
    fuser = build_fuser(cfg.fusion)
    assert isinstance(fuser, DynamicTnTFuser)


def test_bad_views_are_named(scene: SyntheticScene) -> None:
    views = list(scene.views)
    views[1] = dataclasses.replace(views[1], image=views[1].image.float())
    fuser = PcdFuser(PcdFuser.Config())
    with pytest.raises(ValueError, match=r"view 1 .*image: expected uint8"):
        fuser.fuse_reference(views, 1)
    views = list(scene.views)
    views[0] = dataclasses.replace(views[0], confidence=views[0].confidence[:-1])
    with pytest.raises(ValueError, match=r"confidence: expected shape"):
        fuser.fuse_reference(views, 0)
    views = list(scene.views)
    views[0] = dataclasses.replace(views[0], sources=[0, 99])
    with pytest.raises(ValueError, match="invalid source indices"):
        fuser.fuse_reference(views, 0)
    with pytest.raises(ConfigError, match="end_level"):
        build_fuser("mvskit.dynamic_dtu", ["start_level=5", "end_level=3"])


def test_a_dumped_tnt_config_takes_the_values_of_a_new_scene() -> None:
    """A stored config (a run's, a checkpoint's) with another scene set on top uses that
    scene's preset, keeping only the settings given next to the first scene."""
    stored = build_fuser({"type": "mvskit.dynamic_tnt", "scene": "Horse", "conf": 0.3})
    dumped = stored.config.model_dump(mode="json")
    assert "dist_base" not in dumped and dumped["conf"] == 0.3
    assert DynamicTnTFuser.Config.model_validate(dumped) == stored.config
    family = build_fuser(dumped, ["scene=Family"]).config
    assert (family.start_level, family.dist_base, family.rel_diff_base) == (2, 1 / 8, 1 / 1500)
    assert family.conf == 0.3
    lighthouse = build_fuser(dumped, ["scene=Lighthouse"]).config
    assert lighthouse.confidence == "last_stage" and lighthouse.start_level == 3


def test_auto_scene_takes_each_folder_names_preset(scene: SyntheticScene, tmp_path: Path) -> None:
    """``scene: auto`` fuses a folder called ``horse`` with Horse's values (given settings
    still win), gives the same cloud as naming the scene, and refuses an unknown name."""
    auto = build_fuser("mvskit.dynamic_tnt", ["scene=auto", "end_level=9", "threads=1"])
    dumped = auto.config.model_dump(mode="json")
    assert dumped == {"type": "mvskit.dynamic_tnt", "scene": "auto", "end_level": 9, "threads": 1}
    assert DynamicTnTFuser.Config.model_validate(dumped) == auto.config
    horse = auto.for_scene("horse").config
    assert (horse.scene, horse.conf, horse.dist_base, horse.end_level) == ("Horse", 0.2, 0.5, 9)
    assert auto.for_scene("Lighthouse").config.confidence == "last_stage"
    named = build_fuser("mvskit.dynamic_tnt", ["scene=Horse", "end_level=9", "threads=1"])
    assert named.for_scene("anything") is named

    folder = write_mvsnet_scene(scene, tmp_path / "Horse")
    a = fuse_to_ply(auto, MVSNetScene(folder), tmp_path / "auto.ply", progress=False)
    b = fuse_to_ply(named, MVSNetScene(folder), tmp_path / "named.ply", progress=False)
    assert a.points == b.points > 0 and a.fuser == b.fuser
    assert np.array_equal(read_ply(a.ply).xyz, read_ply(b.ply).xyz)
    with pytest.raises(ValueError, match=r"scene folder 'scan1' is not a Tanks"):
        auto.for_scene("scan1")
    with pytest.raises(ValueError, match="for_scene"):
        auto.fuse(MVSNetScene(folder))  # no name to go by
