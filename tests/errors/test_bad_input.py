"""The bad-input table: every case gives one message naming the cause, an exit code of
the documented table (docs/errors.md), and leaves no partial or stray file.

Unwritable outputs are made real, as root too, with a path whose parent is a regular
file (no folder can be created below it; ``chattr`` and read-only binds are not used).
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from mvskit.cli.errors import ExitCode
from mvskit.io import write_pair
from mvskit.io.output import MARKER, SCRATCH
from tests.errors.conftest import mvskit, stray_files

REPO = Path(__file__).resolve().parents[2]

SCAN = "scan1"


def _train(data: Path, out: Path, *extra: str) -> list[str | Path]:
    return [
        "train", "icg_mvsnet", "--data", data, "--kind", "mvsnet", "--out", out,
        "--no-progress", "--set", "train.max_steps=1", "--set", "train.num_workers=0",
        "--set", "train.batch_size=1", *extra,
    ]  # fmt: skip


def _cam(mvs: Path, view: int) -> Path:
    return mvs / SCAN / "cams" / f"{view:08d}_cam.txt"


def _edit_line(path: Path, after: str, row: int, change: Callable[[list[str]], list[str]]) -> None:
    """Changes row ``row`` of the matrix below the header line ``after`` of a cam file."""
    lines = path.read_text().splitlines()
    i = next(n for n, line in enumerate(lines) if line.strip() == after) + 1 + row
    lines[i] = " ".join(change(lines[i].split()))
    path.write_text("\n".join(lines) + "\n")


def _malformed(mvs: Path) -> str:
    path = _cam(mvs, 1)
    path.write_text(path.read_text().replace("extrinsic", "extrnsic", 1))
    return "00000001_cam.txt"


def _nan_extrinsic(mvs: Path) -> str:
    _edit_line(_cam(mvs, 2), "extrinsic", 0, lambda v: [*v[:3], "nan"])
    return "00000002_cam.txt"


def _singular_k(mvs: Path) -> str:
    _edit_line(_cam(mvs, 1), "intrinsic", 1, lambda v: ["0", "0", "0"])
    return "00000001_cam.txt"


def _inverted_range(mvs: Path) -> str:
    path = _cam(mvs, 0)
    lines = path.read_text().splitlines()
    i = next(n for n, line in enumerate(lines) if len(line.split()) == 4 and n > 8)
    near, interval, count, far = lines[i].split()
    lines[i] = f"{far} {-float(interval)} {count} {near}"
    path.write_text("\n".join(lines) + "\n")
    return "00000000_cam.txt"


def _missing_image(mvs: Path) -> str:
    (mvs / SCAN / "images" / "00000001.png").unlink()
    return "images/00000001.png"


def _pair_to_missing_view(mvs: Path) -> str:
    write_pair(mvs / SCAN / "pair.txt", [(0, [1, 7]), (1, [0, 2]), (2, [1, 0])])
    return "pair.txt"


def _size_mismatch(mvs: Path) -> str:
    from PIL import Image

    path = mvs / SCAN / "images" / "00000002.png"
    Image.open(path).resize((20, 16)).save(path)
    return "00000002.png"


DATA_CASES = {
    "malformed cam": _malformed,
    "NaN extrinsic": _nan_extrinsic,
    "singular K": _singular_k,
    "inverted depth range": _inverted_range,
    "missing image": _missing_image,
    "pair to a missing view": _pair_to_missing_view,
    "images of different sizes": _size_mismatch,
}


@pytest.mark.parametrize("case", list(DATA_CASES))
def test_train_refuses_bad_data_before_writing_anything(case: str, mvs: Path, tmp_path: Path):
    names = DATA_CASES[case](mvs)
    run = tmp_path / "run"
    r = mvskit(*_train(mvs, run))
    assert r.code == ExitCode.DATA, (case, r.err)
    assert names in r.err and "Traceback" not in r.err, (case, r.err)
    assert not run.exists(), f"{case}: the run folder was written: {list(run.rglob('*'))}"


def test_a_missing_png_is_named_as_the_png_with_and_without_workers(
    mvs: Path, checkpoint: Path, tmp_path: Path
) -> None:
    (mvs / SCAN / "images" / "00000000.png").unlink()
    errs = []
    for workers in ("0", "1"):
        out = tmp_path / f"out{workers}"
        r = mvskit(
            "infer", checkpoint, "--data", mvs, "--out", out, "--num-workers", workers,
            "--no-previews", "--no-progress",
        )  # fmt: skip
        assert r.code == ExitCode.DATA, r.err
        assert "Traceback" not in r.err and "DataLoader worker" not in r.err, r.err
        errs.append(r.err.replace(str(out), "OUT"))
        assert not out.exists(), "a failed infer left its output folder behind"
    assert errs[0] == errs[1]
    assert "images/00000000.png: image not found" in errs[0] and ".jpg:" not in errs[0]


def _truncated(path: Path, good: Path) -> None:
    data = good.read_bytes()
    path.write_bytes(data[: len(data) // 3])


def _garbage(path: Path, good: Path) -> None:
    path.write_bytes(np.random.default_rng(0).bytes(4096))


class _Payload:
    def __reduce__(self):
        return (Path.touch, (Path(self.flag),))  # type: ignore[attr-defined]


def _pickle_payload(path: Path, good: Path) -> None:
    payload = _Payload()
    payload.flag = str(path.with_suffix(".executed"))  # type: ignore[attr-defined]
    torch.save({"format": "mvskit.checkpoint", "model": payload}, path)


CHECKPOINT_CASES = {"truncated": _truncated, "garbage": _garbage, "pickle": _pickle_payload}


@pytest.mark.parametrize("case", list(CHECKPOINT_CASES))
@pytest.mark.parametrize("command", ["infer", "bench"])
def test_bad_checkpoints_are_one_line(
    case: str, command: str, checkpoint: Path, dataset: Path, tmp_path: Path
) -> None:
    bad = tmp_path / "bad.ckpt"
    CHECKPOINT_CASES[case](bad, checkpoint)
    out = tmp_path / "out"
    if command == "infer":
        r = mvskit("infer", bad, "--data", dataset / "mvs", "--out", out, "--no-progress")
    else:
        r = mvskit("bench", bad, "--size", "32x40", "--views", "2", "--repeats", "1")
    assert r.code == ExitCode.CHECKPOINT, r.err
    assert r.err.count("\n") == 1 and "bad.ckpt" in r.err and "Traceback" not in r.err, r.err
    assert not bad.with_suffix(".executed").exists(), "the checkpoint ran code"
    assert not out.exists()


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("model.feature.type=icg.ivf_fpnn", "did you mean: icg.ivf_fpn"),
        ("model.aggregator.groupz=2", "did you mean 'groups'"),
        ("model.aggregatr.groups=2", "did you mean 'aggregator'"),
        ("trian.max_steps=2", "did you mean 'train'"),
        ("train.optimizr.lr=2", "did you mean 'optimizer'"),
        ("model.num_stages=0", "model.num_stages: 0 is not a number of cascade stages"),
    ],
)
def test_config_errors_are_one_line_with_did_you_mean(override: str, expected: str) -> None:
    r = mvskit("config", "show", "icg_mvsnet", "--set", override)
    assert r.code == ExitCode.USAGE, r.err
    assert expected.lower() in r.err.lower(), r.err
    assert r.err.count("\n") == 1 and "Field required" not in r.err, r.err


def _blocked(tmp_path: Path) -> Path:
    """A path that cannot be created: its parent is a regular file."""
    (tmp_path / "file").write_text("not a folder")
    return tmp_path / "file" / "out"


def test_unwritable_outputs_are_refused_before_any_work(
    dataset: Path, checkpoint: Path, scene_dir: Path, tmp_path: Path
) -> None:
    blocked = _blocked(tmp_path)
    mvs = dataset / "mvs"
    pfm = mvs / SCAN / "depths" / "00000000.pfm"
    commands = {
        "synth": ["synth", blocked, "--quiet"],
        "infer": ["infer", checkpoint, "--data", mvs, "--out", blocked],
        "reconstruct": ["reconstruct", checkpoint, "--data", mvs, "--out", blocked],
        "fuse": ["fuse", scene_dir, "--out", blocked / "x.ply"],
        "train": _train(mvs, blocked),
        "eval": ["eval", "depth", pfm, "--gt", pfm, "--json", blocked / "r.json"],
        "bench": ["bench", "icg_mvsnet", "--json", blocked / "b.json"],
    }
    for name, args in commands.items():
        r = mvskit(*args)
        assert r.code == ExitCode.OUTPUT, (name, r.err)
        assert "is a file, not a folder" in r.err and str(tmp_path / "file") in r.err, r.err
        assert r.err.count("\n") == 1, (name, r.err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_synth_overwrite_removes_only_what_mvskit_wrote(tmp_path: Path) -> None:
    out = tmp_path / "synth"
    args = ["synth", out, "--scenes", "1", "--views", "2", "--size", "16x16", "--quiet"]
    assert mvskit(*args).code == 0
    r = mvskit(*args)
    assert r.code == ExitCode.OUTPUT and "pass --overwrite" in r.err
    (out / "notes.txt").write_text("mine")
    r = mvskit(*args, "--overwrite")
    assert r.code == ExitCode.OUTPUT and "notes.txt, which mvskit did not write" in r.err
    assert (out / "notes.txt").read_text() == "mine"
    (out / "notes.txt").unlink()
    assert mvskit(*args, "--overwrite").code == 0
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("x")
    r = mvskit("synth", foreign, "--quiet", "--overwrite")
    assert r.code == ExitCode.OUTPUT and "is not an mvskit output" in r.err
    assert (foreign / "thesis.tex").exists()
    assert stray_files(tmp_path) == []


def test_fuse_needs_overwrite_and_never_replaces_a_foreign_ply(
    scene_dir: Path, tmp_path: Path
) -> None:
    ply = tmp_path / "cloud.ply"
    assert mvskit("fuse", scene_dir, "--out", ply, "--no-progress").code == 0
    r = mvskit("fuse", scene_dir, "--out", ply, "--no-progress")
    assert r.code == ExitCode.OUTPUT and "exists (an earlier result); pass --overwrite" in r.err
    assert mvskit("fuse", scene_dir, "--out", ply, "--no-progress", "--overwrite").code == 0
    other = tmp_path / "other.ply"
    other.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    r = mvskit("fuse", scene_dir, "--out", other, "--no-progress", "--overwrite")
    assert r.code == ExitCode.OUTPUT and "not written by mvskit" in r.err
    assert other.read_bytes().startswith(b"ply\nformat ascii")
    folder = tmp_path / "plys"
    assert mvskit("fuse", scene_dir, scene_dir, "--out", folder).code == ExitCode.USAGE
    assert mvskit("fuse", scene_dir, "--out", f"{folder}/", "--no-progress").code == 0
    r = mvskit("fuse", scene_dir, "--out", f"{folder}/", "--no-progress")
    assert r.code == ExitCode.OUTPUT and "pass --overwrite" in r.err
    assert sorted(p.name for p in folder.iterdir()) == [MARKER, "scan1.ply"]
    assert stray_files(tmp_path) == []


def test_a_fusion_that_keeps_nothing_says_why(scene_dir: Path, tmp_path: Path) -> None:
    r = mvskit("fuse", scene_dir, "--out", tmp_path / "x.ply", "--no-progress", "--set", "conf=1")
    assert r.code == 0, r.err
    assert "kept no points from 4 view(s)" in r.err
    assert "(threshold conf=1)" in r.err and "0.0% of pixels pass the photometric test" in r.err
    hint = re.search(r"try --set conf=([0-9.]+)", r.err)
    assert hint is not None, r.err
    again = mvskit(
        "fuse", scene_dir, "--out", tmp_path / "y.ply", "--no-progress", "--set",
        f"conf={hint[1]}",
    )  # fmt: skip
    assert again.code == 0 and "kept no points" not in again.err, again.err


def test_stale_temporary_files_are_swept_by_the_next_run(scene_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "plys"
    dead = out / SCRATCH / "999999999-dead"  # no such process
    dead.mkdir(parents=True)
    (dead / ".scan1.ply.x.body").write_bytes(b"\0" * 1000)
    assert mvskit("fuse", scene_dir, "--out", f"{out}/", "--no-progress").code == 0
    assert stray_files(out) == []


def test_a_run_without_a_checkpoint_is_started_again(mvs: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("stale: true\n")
    (run / "train_log.csv").write_text("step,loss\n5,1.0\n")
    r = mvskit(*_train(mvs, run))
    assert r.code == 0, r.err
    assert "wrote no checkpoint; starting it again" in r.out
    assert (run / "model.ckpt").is_file() and "5,1.0" not in (run / "train_log.csv").read_text()
    r = mvskit(*_train(mvs, run))
    assert r.code == ExitCode.USAGE and "pass --resume" in r.err


def test_max_steps_validation_is_labelled_and_printed_once(mvs: Path, tmp_path: Path) -> None:
    r = mvskit(*_train(mvs, tmp_path / "run", "--val-data", str(mvs)))
    assert r.code == 0, r.err
    lines = [line for line in r.out.splitlines() if "validation" in line and "ade" in line]
    assert len(lines) == 1, r.out
    assert "after the train.max_steps stop at step 1 (1 of the 3 steps of epoch 1)" in lines[0]


def test_a_bug_shows_its_traceback_and_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    import mvskit.cli.cmd_config as cmd_config

    def broken():
        return {}["missing"]

    monkeypatch.setattr(cmd_config, "get_registry", broken)
    r = mvskit("config", "presets")
    assert r.code == ExitCode.INTERNAL
    assert "Traceback" in r.err and "This is a bug in mvskit" in r.err


def test_ctrl_c_and_debug(monkeypatch: pytest.MonkeyPatch) -> None:
    import mvskit.cli.cmd_config as cmd_config

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cmd_config, "get_registry", interrupted)
    r = mvskit("config", "presets")
    assert r.code == ExitCode.INTERRUPTED and r.err == "mvskit config: error: interrupted\n"
    monkeypatch.setenv("MVSKIT_DEBUG", "1")
    r = mvskit("config", "show", "icg_mvsnet", "--set", "trian.x=1")
    assert r.code == ExitCode.USAGE and "Traceback" in r.err and "did you mean 'train'" in r.err


def test_the_exit_code_table_is_the_documented_one() -> None:
    text = (REPO / "docs" / "errors.md").read_text(encoding="utf-8")
    rows = dict(re.findall(r"^\| (\d+) \| `(\w+)` \|", text, flags=re.M))
    assert {int(k): v for k, v in rows.items()} == {int(c): c.name for c in ExitCode}


def test_atomic_folder_leaves_nothing_after_a_failure(tmp_path: Path) -> None:
    from mvskit.io.folder import atomic_folder

    with pytest.raises(RuntimeError), atomic_folder(tmp_path / "out") as tmp:
        (tmp / "half").write_text("x")
        raise RuntimeError("stop")
    assert list(tmp_path.iterdir()) == []
    shutil.rmtree(tmp_path / "out", ignore_errors=True)


def test_eval_depth_refuses_a_missing_prediction(dataset: Path, tmp_path: Path) -> None:
    gt = dataset / "mvs" / SCAN / "depths"
    pred = tmp_path / "pred"
    pred.mkdir()
    shutil.copy(gt / "00000000.pfm", pred / "00000000.pfm")
    report = tmp_path / "r.json"
    r = mvskit("eval", "depth", pred, "--gt", gt, "--json", report, "--no-regions")
    assert r.code == ExitCode.DATA and "no prediction for 2 of the 3 ground-truth views" in r.err
    assert "--partial" in r.err and not report.exists()
    r = mvskit("eval", "depth", pred, "--gt", gt, "--json", report, "--no-regions", "--partial")
    assert r.code == 0 and report.is_file()


def test_missing_inputs_name_the_file(dataset: Path, tmp_path: Path) -> None:
    r = mvskit("infer", tmp_path / "nope.ckpt", "--data", dataset / "mvs", "--out", tmp_path / "o")
    assert r.code == ExitCode.CHECKPOINT and "nope.ckpt: no such checkpoint file" in r.err
    r = mvskit("train", "icg_mvsnet", "--data", tmp_path / "none", "--out", tmp_path / "run")
    assert r.code == ExitCode.DATA and "none: no such folder" in r.err
    (tmp_path / "bad.yaml").write_text("a: [1\n")
    r = mvskit("config", "show", tmp_path / "bad.yaml")
    assert r.code == ExitCode.USAGE and "bad.yaml: not valid YAML" in r.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]


def test_a_worker_error_in_training_is_one_line_and_leaves_no_run(
    mvs: Path, tmp_path: Path
) -> None:
    image = mvs / SCAN / "images" / "00000001.png"
    data = image.read_bytes()
    image.write_bytes(data[: len(data) // 2])  # the header reads, the pixels do not
    run = tmp_path / "run"
    r = mvskit(*_train(mvs, run, "--set", "train.num_workers=1"))
    assert r.code == ExitCode.DATA, r.err
    assert "00000001.png: cannot decode the image" in r.err and "Traceback" not in r.err
    assert "DataLoader worker" not in r.err
    assert not run.exists(), sorted(p.name for p in run.rglob("*"))
