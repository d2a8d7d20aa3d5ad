"""``mvskit train`` through its entry point: what it refuses, and what it says."""

from __future__ import annotations

from pathlib import Path

from mvskit.cli import main


def _train(data: Path, out: Path, *extra: str) -> list[str]:
    return [
        "train",
        "icg_mvsnet",
        "--data",
        str(data / "mvs"),
        "--out",
        str(out),
        "--no-progress",
        "--set",
        "data.kind=mvsnet",
        "--set",
        "data.options.num_views=3",
        "--set",
        "train.batch_size=2",
        "--set",
        "train.max_steps=1",
        "--set",
        "train.num_workers=0",
        *extra,
    ]


def test_refusals_name_the_problem(synth_small: Path, tmp_path: Path, capsys) -> None:
    cases = [
        (["--set", "loss=null"], "has no 'loss:' section"),
        (["--set", "train.batch_size=100"], "fewer than one global batch (train.batch_size 100)"),
        (["--set", "data.options.num_view=3"], "unknown option(s) num_view"),
        (["--set", "train.micro_batch_size=3"], "micro_batch_size 3 does not divide"),
    ]
    for extra, message in cases:
        assert main(_train(synth_small, tmp_path / "x", *extra)) == 2
        err = capsys.readouterr().err
        assert message in err, (extra, err)
        assert not (tmp_path / "x").exists()
    assert (
        main(
            ["train", "icg_mvsnet", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "y")]
        )
        == 3
    )
    assert "nope: no such folder" in capsys.readouterr().err


def test_amp_on_cpu_is_a_notice(synth_small: Path, tmp_path: Path, capsys) -> None:
    assert main(_train(synth_small, tmp_path / "run", "--set", "train.amp=true")) == 0
    out = capsys.readouterr().out
    assert "train.amp applies on CUDA only" in out and "done: 1 steps" in out
    assert main(_train(synth_small, tmp_path / "run")) == 2
    assert "already holds a training run with checkpoints; pass --resume" in capsys.readouterr().err
