"""Dataset adapters: sample contents, options, resolution policies, layouts, collate."""

from __future__ import annotations

import random
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from mvskit.data import (
    MVSSample,
    Resize,
    build_dataset,
    collate,
    dataset_kinds,
    depth_hypotheses,
    detect_kind,
    official_size,
)
from mvskit.geometry.camera import scale_intrinsics
from mvskit.io import (
    Camera,
    DataError,
    read_cam,
    write_cam,
    write_image,
    write_pair,
    write_pfm,
)
from mvskit.synth import SynthDataset


def test_sample_matches_files(synth: SynthDataset) -> None:
    ds = build_dataset("mvsnet", synth.mvs)
    sample = ds[0]
    scan = synth.mvs / sample.meta["scan"]
    ids = sample.meta["view_ids"]
    assert sample.images.shape == (5, 3, 64, 80) and sample.images.dtype == torch.float32
    assert float(sample.images.min()) >= 0 and float(sample.images.max()) <= 1
    for k, vid in enumerate(ids):
        cam = read_cam(scan / "cams" / f"{vid:08d}_cam.txt")
        assert torch.equal(sample.intrinsics[k], torch.from_numpy(cam.K))
        assert torch.equal(sample.cam_from_world[k], torch.from_numpy(cam.cam_from_world))
    assert sample.depth is not None and sample.mask is not None and sample.mask.all()
    assert sample.depth_values is not None and sample.depth_values.shape == (192,)
    assert float(sample.depth_range[0]) <= float(sample.depth[sample.mask].min())
    assert float(sample.depth_range[1]) >= float(sample.depth.max())


def test_collate_and_dataloader(synth: SynthDataset) -> None:
    ds = build_dataset("mvsnet", synth.mvs, num_views=3)
    batch = next(iter(DataLoader(ds, batch_size=4, collate_fn=collate)))
    assert batch.images.shape == (4, 3, 3, 64, 80) and batch.depth.shape == (4, 64, 80)
    assert batch.meta["scan"] == ["scan1"] * 4 and batch.meta["depth_values"].shape == (4, 192)
    assert ds[1].to_batch().batch_size == 1
    other = build_dataset("mvsnet", synth.mvs, num_views=4)[0]
    with pytest.raises(ValueError, match="equal view counts"):
        collate([ds[0], other])
    bare = MVSSample(ds[0].images, ds[0].intrinsics, ds[0].cam_from_world, ds[0].depth_range)
    with pytest.raises(ValueError, match="no depth"):
        collate([ds[0], bare])


def test_views_from_pair_file(synth: SynthDataset, tmp_path: Path) -> None:
    root = tmp_path / "mvs"
    shutil.copytree(synth.mvs, root)
    write_pair(root / "scan1" / "pair.txt", [(0, [2, 1]), (1, [0]), (2, [])])
    shutil.rmtree(root / "scan2")
    every = build_dataset("mvsnet", root, num_views=None)
    assert [s.meta["view_ids"] for s in every] == [[0, 2, 1], [1, 0]]  # view 2: no sources
    repeat = build_dataset("mvsnet", root, num_views=4)
    assert [s.meta["view_ids"] for s in repeat] == [[0, 2, 1, 2], [1, 0, 0, 0]]
    assert len(build_dataset("mvsnet", root, num_views=3, few_sources="skip")) == 1
    with pytest.raises(DataError, match=r"pair\.txt:4: view 1 lists 1 sources"):
        build_dataset("mvsnet", root, num_views=3, few_sources="error")
    random.seed(0)
    picks = {
        tuple(
            build_dataset("mvsnet", synth.mvs, num_views=3, random_sources=True)[0].meta["view_ids"]
        )
        for _ in range(12)
    }
    assert len(picks) > 1 and all(p[0] == 0 and len(set(p)) == 3 for p in picks)


def test_augmentations_are_off_by_default_and_consistent(synth: SynthDataset) -> None:
    plain = build_dataset("dtu_train", synth.dtu, lights=[3])[0]
    scaled = build_dataset("dtu_train", synth.dtu, lights=[3], scale_range=(2.0, 2.0))[0]
    assert torch.equal(plain.images, scaled.images)
    torch.testing.assert_close(scaled.depth, plain.depth * 2)
    torch.testing.assert_close(scaled.depth_range, plain.depth_range * 2)
    torch.testing.assert_close(scaled.cam_from_world[:, :3, 3], plain.cam_from_world[:, :3, 3] * 2)
    assert torch.equal(scaled.cam_from_world[:, :3, :3], plain.cam_from_world[:, :3, :3])
    random.seed(1)
    a = build_dataset("dtu_train", synth.dtu, lights=[3], color_jitter=(0.5, 0.5))[0]
    random.seed(1)
    b = build_dataset("dtu_train", synth.dtu, lights=[3], color_jitter=(0.5, 0.5))[0]
    assert torch.equal(a.images, b.images) and not torch.equal(a.images, plain.images)
    assert torch.equal(a.intrinsics, plain.intrinsics) and torch.equal(a.depth, plain.depth)
    with pytest.raises(ValueError, match="scale_range must satisfy 0 < lo <= hi"):
        build_dataset("dtu_train", synth.dtu, scale_range=(1.25, 0.8))  # before any sample
    with pytest.raises(ValueError, match="color_jitter .* must not be negative"):
        build_dataset("dtu_train", synth.dtu, color_jitter=(-0.5, 0.5))


def test_official_resize_rule_and_intrinsics() -> None:
    assert official_size(1200, 1600, 864, 1152) == (832, 1152)  # ICG's DTU setting
    assert official_size(1200, 1600, 144, 192) == (128, 192)
    assert official_size(1200, 1600, 1200, 1600) == (1152, 1600)  # GeoMVSNet's default
    assert official_size(1080, 1920, 1080, 2048) == (1024, 1920)
    plan = Resize.official(864, 1152).plan(1200, 1600)
    K = np.array([[2892.33, 0, 823.2], [0, 2883.17, 619.07], [0, 0, 1]], dtype=np.float32)
    got = plan.intrinsics(K)
    want = K.copy()
    want[0] *= np.float32(1152 / 1600)
    want[1] *= np.float32(832 / 1200)
    assert got.dtype == np.float32 and np.array_equal(got, want)


@pytest.mark.parametrize("centred", [False, True])
def test_resize_intrinsics_follow_scale_intrinsics(centred: bool) -> None:
    K = np.array([[300.0, 0.5, 159.5], [0, 310.0, 119.5], [0, 0, 1]])
    plan = Resize.size(120, 200, pixel_centres=centred).plan(240, 320)
    want = scale_intrinsics(torch.from_numpy(K), 200 / 320, 120 / 240, pixel_centres=centred)
    np.testing.assert_allclose(plan.intrinsics(K), want.numpy(), rtol=1e-6)
    image = np.random.default_rng(0).random((240, 320, 3)).astype(np.float32)
    assert plan.image(image).shape == (120, 200, 3)
    depth = np.arange(240 * 320, dtype=np.float32).reshape(240, 320)
    assert plan.map(depth).shape == (120, 200)


def test_crop_and_parse() -> None:
    plan = Resize.parse("crop:64").plan(1080, 1920)
    assert plan.output == (1024, 1920) and plan.crop == (28, 0, 1024, 1920)
    K = np.array([[1000.0, 0, 960], [0, 1000, 540], [0, 0, 1]], dtype=np.float32)
    assert plan.intrinsics(K)[1, 2] == 512 and plan.intrinsics(K)[0, 2] == 960
    assert Resize.parse("scale:0.5").plan(64, 80).output == (32, 40)
    assert Resize.parse("fit:32x32").plan(64, 80).output == (26, 32)
    assert Resize.parse({"mode": "size", "height": 8, "width": 8}).plan(5, 5).output == (8, 8)
    assert Resize.parse(None).plan(5, 7).identity
    with pytest.raises(ValueError, match="cannot read the resize policy"):
        Resize.parse("official:big")
    with pytest.raises(ValueError, match="not one of"):
        Resize.parse("zoom:2x2")


def test_resize_applies_to_ground_truth(synth: SynthDataset) -> None:
    full = build_dataset("mvsnet", synth.mvs)[0]
    half = build_dataset("mvsnet", synth.mvs, resize="size:32x40")[0]
    assert half.images.shape[-2:] == (32, 40) and half.depth.shape == (32, 40)
    torch.testing.assert_close(
        half.intrinsics, scale_intrinsics(full.intrinsics, 0.5, 0.5, pixel_centres=True)
    )
    # centred nearest neighbour: output pixel i <- input pixel 2 i + 1 (exact for depth)
    assert torch.equal(half.depth, full.depth[1::2, 1::2])


def test_depth_rules(tmp_path: Path) -> None:
    K = np.diag([100.0, 100.0, 1.0])
    cam = read_cam(write_cam(tmp_path / "a.txt", K, np.eye(4), 425.0, 2.5))
    rng, values = depth_hypotheses(cam, "arange", 192, 1.06)
    assert float(rng[1]) == np.float32(931.1488) and values is not None and values[-1] == rng[1]
    assert float(depth_hypotheses(cam, "half", 192, 1.06)[0][1]) == np.float32(932.475)
    assert float(depth_hypotheses(cam, "full", 192, 1.06)[0][1]) == np.float32(933.8)
    four = read_cam(write_cam(tmp_path / "b.txt", K, np.eye(4), 425.0, 5.0, 96, 900.0))
    assert float(depth_hypotheses(four, "arange", 192)[0][1]) == pytest.approx(
        425 + 2.5 * 191, rel=1e-6
    )
    assert float(depth_hypotheses(four, "file")[0][1]) == 900.0
    three = read_cam(write_cam(tmp_path / "c.txt", K, np.eye(4), 0.5, 0.01, 192))
    with pytest.raises(DataError, match=r"c\.txt:12: depth rule 'file'.*NUM_DEPTH"):
        depth_hypotheses(three, "file")  # would read NUM_DEPTH (192) as the far end
    tanks = Camera(
        K.astype(np.float32),
        np.eye(4, dtype=np.float32),
        5.0,
        2.0,
        depth_line=(5.0, 2.0),
        path=tmp_path / "t_cam.txt",
        depth_line_no=12,
    )
    with pytest.raises(DataError, match=r"t_cam\.txt:12: inverted depth range"):
        depth_hypotheses(tanks, "file")


def _layout_from_synth(synth: SynthDataset, root: Path, kind: str) -> Path:
    """Re-arranges the synthetic scan 1 into the BlendedMVS, Tanks or DTU test layout."""
    src = synth.mvs / "scan1"
    n = 5
    for v in range(n):
        cam = read_cam(src / "cams" / f"{v:08d}_cam.txt")
        image = (src / "images" / f"{v:08d}.png").read_bytes()
        if kind == "blendedmvs":
            scan = root / "5a3ca9cb270f1b4fbd1ec56d"
            (scan / "blended_images").mkdir(parents=True, exist_ok=True)
            (scan / "blended_images" / f"{v:08d}.jpg").write_bytes(image)
            write_cam(scan / "cams" / f"{v:08d}_cam.txt", cam)
            (scan / "rendered_depth_maps").mkdir(exist_ok=True)
            shutil.copy(src / "depths" / f"{v:08d}.pfm", scan / "rendered_depth_maps")
        elif kind == "tanks":
            scan = root / "intermediate" / "Family"
            (scan / "images").mkdir(parents=True, exist_ok=True)
            (scan / "images" / f"{v:08d}.jpg").write_bytes(image)
            write_cam(
                scan / "cams" / f"{v:08d}_cam.txt",
                cam.K,
                cam.cam_from_world,
                cam.depth_min,
                cam.depth_max,
            )  # short-range style 'MIN MAX'
        else:
            (root / "Rectified" / "scan9").mkdir(parents=True, exist_ok=True)
            (root / "Rectified" / "scan9" / f"rect_{v + 1:03d}_3_r5000.png").write_bytes(image)
            write_cam(root / "Cameras" / f"{v:08d}_cam.txt", cam)
    pair = src / "pair.txt"
    target = {
        "blendedmvs": root / "5a3ca9cb270f1b4fbd1ec56d" / "cams" / "pair.txt",
        "tanks": root / "intermediate" / "Family" / "pair.txt",
        "dtu_test": root / "Cameras" / "pair.txt",
    }[kind]
    shutil.copy(pair, target)
    return root


@pytest.mark.parametrize("kind", ["blendedmvs", "tanks", "dtu_test"])
def test_other_layouts(synth: SynthDataset, tmp_path: Path, kind: str) -> None:
    root = _layout_from_synth(synth, tmp_path / kind, kind)
    assert detect_kind(root) == kind
    reference = build_dataset("mvsnet", synth.mvs, scans=["scan1"])[0]
    sample = build_dataset(kind, root, resize=None, num_views=5)[0]
    assert torch.equal(sample.images, reference.images)
    assert torch.equal(sample.cam_from_world, reference.cam_from_world)
    assert torch.equal(sample.intrinsics, reference.intrinsics)
    cam = read_cam(synth.mvs / "scan1" / "cams" / "00000000_cam.txt")
    if kind in ("blendedmvs", "tanks"):
        assert sample.depth_range.tolist() == pytest.approx([cam.depth_min, cam.depth_max])
    if kind == "blendedmvs":
        assert torch.equal(sample.depth, reference.depth) and sample.mask.all()
        normal = build_dataset(kind, root, normalize_scale=True)[0]
        assert float(normal.depth_range[0]) == pytest.approx(100.0)
    if kind == "tanks":
        cropped = build_dataset(kind, root)[0]  # default: crop the height to a multiple of 64
        assert cropped.images.shape[-2:] == (64, 64)


def test_scans_by_name_or_list_file(synth: SynthDataset, tmp_path: Path) -> None:
    one = build_dataset("mvsnet", synth.mvs, scans="scan2")  # what `--scans scan2` passes
    assert one.scans == ["scan2"] and {e.scan for e in one.entries} == {"scan2"}
    assert build_dataset("dtu_train", synth.dtu, scans="scan1", lights=[3]).scans == ["scan1"]
    listed = build_dataset("mvsnet", synth.mvs, scans=synth.list_file("all"))
    assert listed.scans == synth.scans


def test_dtu_raw_resolution_crops_the_ground_truth_like_the_images(tmp_path: Path) -> None:
    """``resolution="raw"``: 1600x1200 images and depth, both centre-cropped to 1280x1024
    (the depth used to keep the stored size, so no sample with ground truth loaded)."""
    K = np.array([[361.5, 0, 82.0], [0, 361.5, 66.0], [0, 0, 1]])  # at 1/4 of 640x512
    ys, xs = np.mgrid[0:1200, 0:1600]
    depth = (500 + xs + 2 * ys).astype(np.float32)  # every pixel tells where it came from
    for v in range(2):
        E = np.eye(4)
        E[0, 3] = -10.0 * v
        write_cam(tmp_path / "Cameras" / "train" / f"{v:08d}_cam.txt", K, E, 425.0, 2.5)
        name = f"rect_{v + 1:03d}_3_r5000.png"
        write_image(
            tmp_path / "Rectified" / "scan1_train" / name, np.zeros((512, 640, 3), np.uint8)
        )
        write_image(
            tmp_path / "Rectified_raw" / "scan1" / name, np.zeros((1200, 1600, 3), np.uint8)
        )
        write_pfm(tmp_path / "Depths_raw" / "scan1" / f"depth_map_{v:04d}.pfm", depth)
    write_pair(tmp_path / "Cameras" / "pair.txt", [(0, [1]), (1, [0])])
    sample = build_dataset("dtu_train", tmp_path, num_views=2, resolution="raw")[0]
    assert sample.images.shape == (2, 3, 1024, 1280) and sample.depth.shape == (1024, 1280)
    assert torch.equal(sample.depth, torch.from_numpy(depth[88 : 88 + 1024, 160 : 160 + 1280]))
    assert sample.mask.all()
    torch.testing.assert_close(sample.intrinsics[0], torch.from_numpy(K * [[8], [8], [1]]).float())
    with pytest.raises(ValueError, match="depth_source='low'"):
        build_dataset("dtu_train", tmp_path, resolution="raw", depth_source="low")


def test_factory() -> None:
    assert set(dataset_kinds()) == {"mvsnet", "dtu_train", "dtu_test", "blendedmvs", "tanks"}
    with pytest.raises(ValueError, match="did you mean 'tanks'"):
        build_dataset("tank", ".")
    with pytest.raises(ValueError, match="did you mean 'num_views'"):
        build_dataset("mvsnet", ".", num_view=3)


def test_different_image_sizes_in_one_sample(synth_copy: SynthDataset) -> None:
    image = synth_copy.mvs / "scan1" / "images" / "00000003.png"
    write_image(image, np.zeros((48, 80, 3), np.uint8))
    ds = build_dataset("mvsnet", synth_copy.mvs, scans=["scan1"])
    with pytest.raises(DataError) as err:
        ds[0]
    assert str(image) in str(err.value) and "different sizes" in str(err.value)
    assert "00000000.png" in str(err.value)
    resized = build_dataset("mvsnet", synth_copy.mvs, scans=["scan1"], size_mismatch="resize")
    assert resized[0].images.shape == (5, 3, 64, 80)
