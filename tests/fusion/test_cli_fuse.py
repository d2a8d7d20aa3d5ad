"""``mvskit fuse`` through the installed entry point, and the MVSNet scene loader."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mvskit.cli import main
from mvskit.fusion import DynamicDTUFuser
from mvskit.fusion.scene import MVSNetScene
from mvskit.fusion.synthetic import SyntheticScene, write_mvsnet_scene
from mvskit.io import DataError, MissingFileError, write_image
from mvskit.io.ply import read_ply


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).with_name("mvskit")
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "mvskit.cli"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def folder(scene: SyntheticScene, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_mvsnet_scene(scene, tmp_path_factory.mktemp("mvs") / "scan7")


def test_scene_loader_reads_what_was_written(scene: SyntheticScene, folder: Path) -> None:
    loaded = MVSNetScene(folder)
    assert len(loaded) == len(scene.views) and loaded.name == "scan7"
    for a, b in zip(loaded, scene.views):
        assert torch.equal(a.depth, b.depth) and torch.equal(a.image, b.image)
        assert torch.equal(a.K, b.K) and a.sources == b.sources


def test_fuse_writes_the_same_cloud_as_the_api(
    scene: SyntheticScene, folder: Path, tmp_path: Path
) -> None:
    out = tmp_path / "cloud.ply"
    report = tmp_path / "report.json"
    res = run_cli(
        "fuse",
        str(folder),
        "--out",
        str(out),
        "--set",
        "conf=0.4",
        "--masks",
        "--json",
        str(report),
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    ply = read_ply(out)
    cloud = DynamicDTUFuser(DynamicDTUFuser.Config(conf=0.4)).fuse(scene.views)
    assert np.array_equal(ply.xyz, cloud.xyz.double().numpy())
    assert np.array_equal(ply.rgb, cloud.rgb.numpy())
    data = json.loads(report.read_text())
    assert data["scenes"][0]["points"] == len(cloud)
    assert sum(v["points"] for v in data["scenes"][0]["per_view"]) == len(cloud)
    assert (folder / "mask" / "00000000_final.png").is_file()
    assert "scan7" in res.stdout and "points" in res.stdout


def test_fuse_several_scenes_into_a_folder(folder: Path, tmp_path: Path) -> None:
    other = tmp_path / "scan8"
    shutil.copytree(folder, other)
    res = run_cli(
        "fuse",
        str(folder),
        str(other),
        "--out",
        str(tmp_path / "plys"),
        "--fuser",
        "mvskit.pcd",
        "--set",
        "min_views=2",
        "--set",
        "voxel_size=1.5",
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    written = sorted(p.name for p in (tmp_path / "plys").iterdir())
    assert written == [".mvskit-output.json", "scan7.ply", "scan8.ply"]


def test_scenes_of_one_name_are_not_fused_into_one_file(
    folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "elsewhere" / folder.name
    shutil.copytree(folder, other)
    code = main(["fuse", str(folder), str(other), "--out", str(tmp_path / "plys"), "--no-progress"])
    assert code == 2 and "would both be written to" in capsys.readouterr().err
    assert not (tmp_path / "plys").exists()
    # every scene is checked before the first is fused
    (other / "cams" / "00000001_cam.txt").unlink()
    renamed = other.rename(tmp_path / "elsewhere" / "scan9")
    code = main(["fuse", str(folder), str(renamed), "--out", str(tmp_path / "plys")])
    assert code == 3 and "00000001_cam.txt" in capsys.readouterr().err
    assert not (tmp_path / "plys").exists()


def test_several_scenes_are_not_written_to_a_ply_path(
    folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "scan8"
    shutil.copytree(folder, other)
    code = main(["fuse", str(folder), str(other), "--out", str(tmp_path / "two.ply")])
    err = capsys.readouterr().err
    assert code == 2 and "2 scenes are written to a folder" in err and "two.ply" in err
    assert not (tmp_path / "two.ply").exists()


def test_a_fuser_name_and_a_config_file_are_not_both_taken(
    folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "fusion.yaml"
    config.write_text("fusion: {type: mvskit.pcd}\n")
    both = ["--fuser", "mvskit.dynamic_dtu", "--config", str(config)]
    code = main(["fuse", str(folder), "--out", str(tmp_path / "c.ply"), *both])
    assert code == 2 and "not both" in capsys.readouterr().err
    code = main(["reconstruct", "net.ckpt", "--data", str(folder), "--out", str(tmp_path), *both])
    assert code == 2 and "not both" in capsys.readouterr().err


def test_the_current_folder_is_named_after_itself(
    folder: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(folder)
    assert MVSNetScene(".").name == folder.name


def test_fuse_errors_are_clear(folder: Path, tmp_path: Path) -> None:
    res = run_cli("fuse", str(folder), "--out", str(tmp_path / "c.ply"), "--fuser", "mvskit.pdc")
    assert res.returncode == 2 and "did you mean" in res.stderr.lower()
    broken = tmp_path / "broken"
    shutil.copytree(folder, broken)
    (broken / "depth_est" / "00000002.pfm").unlink()
    res = run_cli("fuse", str(broken), "--out", str(tmp_path / "c.ply"))
    assert res.returncode == 3 and "00000002.pfm" in res.stderr
    assert not (tmp_path / "c.ply").exists()


def test_scene_loader_checks_files(folder: Path, tmp_path: Path) -> None:
    copy = tmp_path / "s"
    shutil.copytree(folder, copy)
    big = np.repeat(np.repeat(MVSNetScene(copy)[0].image.numpy(), 2, 0), 2, 1)
    (copy / "images" / "00000000.png").unlink()
    write_image(copy / "images" / "00000000.png", big)
    assert torch.equal(MVSNetScene(copy)[0].image, MVSNetScene(folder)[0].image)
    write_image(copy / "images" / "00000000.png", big[:-3])
    with pytest.raises(DataError, match="integer multiple"):
        MVSNetScene(copy)[0]
    (copy / "cams" / "00000001_cam.txt").unlink()
    with pytest.raises(MissingFileError, match="00000001_cam.txt"):
        MVSNetScene(copy)


def test_fuse_auto_scene_checks_every_folder_name_first(folder: Path, tmp_path: Path) -> None:
    """With ``scene=auto`` a folder that is no Tanks and Temples scene stops the command
    before any scene is fused; named folders fuse with their own presets."""
    horse = tmp_path / "Horse"
    family = tmp_path / "family"
    shutil.copytree(folder, horse)
    shutil.copytree(folder, family)
    out = tmp_path / "plys"
    common = ["--fuser", "mvskit.dynamic_tnt", "--set", "scene=auto", "--no-progress"]
    res = run_cli("fuse", str(horse), str(folder), "--out", str(out), *common)
    assert res.returncode == 2 and "'scan7' is not a Tanks and Temples scene" in res.stderr
    assert not out.exists() or not any(out.iterdir())
    report = tmp_path / "report.json"
    res = run_cli(
        "fuse", str(horse), str(family), "--out", str(out), *common, "--json", str(report)
    )
    assert res.returncode == 0, res.stderr
    scenes = {s["scene"]: s for s in json.loads(report.read_text())["scenes"]}
    assert scenes["Horse"]["fuser"]["scene"] == "Horse"
    assert scenes["family"]["fuser"]["scene"] == "Family"
    assert (out / "Horse.ply").is_file() and (out / "family.ply").is_file()
