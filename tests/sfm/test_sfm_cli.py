"""``mvskit sfm`` without pycolmap, its argument choices, and its input checks (none of
these run structure-from-motion, so they need no pycolmap)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mvskit.cli import cmd_sfm, main
from mvskit.colmap import pairs, sfm
from mvskit.colmap.sfm import SfmError, default_scan_name, list_images


def test_without_pycolmap_the_command_says_so_in_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, "pycolmap", None)  # import pycolmap raises ImportError
    assert not sfm.pycolmap_available()
    out = tmp_path / "out"
    assert main(["sfm", str(tmp_path), str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("mvskit sfm: error: structure-from-motion needs pycolmap")
    assert "pip install 'mvskit[sfm]'" in err and "every other mvskit command works" in err
    assert not out.exists()


def test_mvskit_and_its_cli_do_not_import_pycolmap() -> None:
    code = (
        "import sys\n"
        "import mvskit, mvskit.colmap, mvskit.colmap.sfm\n"
        "from mvskit.cli import build_parser\n"
        "build_parser().parse_args(['sfm', 'a', 'b'])\n"
        "assert 'pycolmap' not in sys.modules, 'pycolmap imported'\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_cli_choices_agree_with_the_library() -> None:
    assert cmd_sfm.MATCHING_MODES == pairs.MATCHING_MODES
    assert cmd_sfm.AUTO_EXHAUSTIVE_MAX == pairs.AUTO_EXHAUSTIVE_MAX
    assert cmd_sfm.CAMERA_MODES == sfm.CAMERA_MODES


def test_image_listing(tmp_path: Path) -> None:
    for name in ("b10.JPG", "b2.png", ".hidden.png", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "c.png").write_bytes(b"")
    assert list_images(tmp_path) == ["b2.png", "b10.JPG"]
    (tmp_path / "b2.png").unlink()
    with pytest.raises(SfmError, match="found 1 image .* needs at least 2"):
        list_images(tmp_path)
    with pytest.raises(NotADirectoryError, match="not an image folder"):
        list_images(tmp_path / "missing")


def test_default_scan_name(tmp_path: Path) -> None:
    assert default_scan_name(tmp_path / "castle" / "images") == "castle"
    assert default_scan_name(tmp_path / "castle_photos") == "castle_photos"
