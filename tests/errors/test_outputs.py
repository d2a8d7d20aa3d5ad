"""Earlier results: ``infer``'s marker, ``--overwrite`` and ``--resume``
(:func:`mvskit.cli.common.prepare_run_output`, which ``infer`` and ``reconstruct`` call),
and the scratch folder of an output."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
from torch.utils.data import DataLoader

from mvskit.cli.common import prepare_run_output
from mvskit.data import build_dataset, collate
from mvskit.inference import run_inference
from mvskit.io.errors import OutputError
from mvskit.io.output import MARKER, SCRATCH, OutputFolder, atomic_write_text, scratch
from mvskit.network.checkpoint import load_network
from tests.errors.conftest import stray_files


def _args(out: Path, *, overwrite: bool = False, resume: bool = False) -> argparse.Namespace:
    return argparse.Namespace(out=str(out), overwrite=overwrite, resume=resume)


def test_infer_records_its_scans_and_resume_skips_the_finished(
    dataset: Path, checkpoint: Path, tmp_path: Path
) -> None:
    ds = build_dataset("mvsnet", dataset / "mvs", num_views=2)
    out = tmp_path / "out"
    ds = prepare_run_output(_args(out), ds, "infer")  # a new folder: nothing to keep
    assert json.loads((out / MARKER).read_text())["entries"] == ["scan1"]
    loader = DataLoader(ds, batch_size=1, num_workers=0, collate_fn=collate)
    run_inference(load_network(checkpoint), loader, out, previews=False, progress=False)
    marker = OutputFolder(out, "infer")
    assert marker.finished() == ["scan1"] and (out / "scan1" / "pair.txt").is_file()
    assert stray_files(out) == []

    with pytest.raises(OutputError, match=r"earlier `mvskit infer` \(scan1\); pass --overwrite"):
        prepare_run_output(_args(out), ds, "infer")
    left = prepare_run_output(_args(out, resume=True), ds, "infer")
    assert len(left) == 0 and (out / "scan1" / "pair.txt").is_file()

    (out / "mine.txt").write_text("keep")
    again = prepare_run_output(_args(out, overwrite=True), ds, "infer")
    assert len(again) == len(ds) and not (out / "scan1").exists()
    assert (out / "mine.txt").read_text() == "keep"


def test_a_scan_folder_mvskit_did_not_write_is_never_replaced(
    dataset: Path, tmp_path: Path
) -> None:
    ds = build_dataset("mvsnet", dataset / "mvs", num_views=2)
    out = tmp_path / "out"
    (out / "scan1").mkdir(parents=True)
    (out / "scan1" / "notes.txt").write_text("mine")
    for flags in ({}, {"overwrite": True}, {"resume": True}):
        with pytest.raises(OutputError, match="scan1, which mvskit did not write here"):
            prepare_run_output(_args(out, **flags), ds, "infer")
    assert (out / "scan1" / "notes.txt").read_text() == "mine"


def test_scratch_holds_the_temporary_files_and_goes_away(tmp_path: Path) -> None:
    seen = []
    with pytest.raises(KeyboardInterrupt), scratch(tmp_path):
        atomic_write_text(tmp_path / "a" / "b.txt", "x")
        seen = list((tmp_path / SCRATCH).iterdir())
        raise KeyboardInterrupt
    assert len(seen) == 1 and (tmp_path / "a" / "b.txt").read_text() == "x"
    assert stray_files(tmp_path) == []
