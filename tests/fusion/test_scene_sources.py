"""MVSNetScene loads source views without their colours, and fusing from files equals
fusing the same views in memory."""

from __future__ import annotations

from pathlib import Path

import torch

from mvskit.fusion import DynamicDTUFuser
from mvskit.fusion.loop import REMAP_MODE
from mvskit.fusion.scene import MVSNetScene
from mvskit.fusion.synthetic import SyntheticScene, write_mvsnet_scene


def test_source_views_skip_the_image_until_needed(scene: SyntheticScene, tmp_path: Path) -> None:
    mvs = MVSNetScene(write_mvsnet_scene(scene, tmp_path / "scan1"))
    src = mvs.source_view(2)
    truth = scene.views[2]
    assert torch.equal(src.depth, truth.depth) and torch.equal(src.K, truth.K)
    assert torch.equal(src.cam_from_world, truth.cam_from_world)
    assert src.image.shape == truth.image.shape and int(src.image.max()) == 0
    src.check("source")
    full = mvs[2]  # decodes the image now, reusing the loaded maps
    assert torch.equal(full.image, truth.image) and full.depth is src.depth
    assert mvs.source_view(2) is full  # a loaded view serves as a source as it is


def test_fusing_files_equals_fusing_in_memory(scene: SyntheticScene, tmp_path: Path) -> None:
    fuser = DynamicDTUFuser(DynamicDTUFuser.Config(remap=REMAP_MODE))
    mvs = MVSNetScene(write_mvsnet_scene(scene, tmp_path / "scan1"))
    for ref in range(3):
        a, b = fuser.fuse_reference(mvs, ref), fuser.fuse_reference(scene.views, ref)
        assert torch.equal(a.final_mask, b.final_mask)
        assert torch.equal(a.points.xyz, b.points.xyz) and torch.equal(a.points.rgb, b.points.rgb)
