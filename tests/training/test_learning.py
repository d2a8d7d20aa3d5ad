"""Training from scratch on synthetic scenes lowers the validation depth error by more than
any untrained network of the same architecture achieves (several random inits)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from mvskit import CascadeMVSNet, load_config
from mvskit.cli import main
from mvskit.data import build_dataset, collate
from mvskit.training.data import val_loader
from mvskit.training.distributed import DistInfo
from mvskit.training.state import seed_everything
from mvskit.training.validate import validate

OVERRIDES = [
    "data.kind=mvsnet",
    "data.options.num_views=3",
    "data.train.scans=../lists/train.txt",
    "data.val.scans=../lists/val.txt",
    "train.batch_size=2",
    "train.epochs=8",
    "train.schedule.warmup_iters=10",
    "train.schedule.milestones=[6]",
    "train.validate_every=8",
    "train.log_every=1",
    "train.num_workers=0",
    "train.checkpoint_every=0",
]


def _untrained(seed: int, val) -> dict[str, float]:
    cfg = load_config("icg_mvsnet", OVERRIDES)
    seed_everything(seed)
    net = CascadeMVSNet(cfg)
    return validate(net, val_loader(val, batch_size=1, dist=DistInfo(), collate=collate))


@pytest.mark.slow
def test_training_lowers_the_validation_error(tmp_path: Path) -> None:
    data = tmp_path / "data"
    options = "--scenes 6 --views 3 --size 64x80 --seed 2 --lights 1 --quiet"
    assert main(["synth", str(data), *options.split()]) == 0
    val = build_dataset("mvsnet", data / "mvs", scans="../lists/val.txt", num_views=3)
    # the run initialises with train.seed (0); two other draws of random weights as well
    untrained = [_untrained(seed, val) for seed in (0, 1, 2)]
    best_ade = min(m["ade"] for m in untrained)
    best_tde = min(m["tde_16"] for m in untrained)

    run = tmp_path / "run"
    args = ["train", "icg_mvsnet", "--data", str(data / "mvs"), "--out", str(run), "--no-progress"]
    for item in OVERRIDES:
        args += ["--set", item]
    assert main(args) == 0
    with (run / "val_log.csv").open() as f:
        final = list(csv.DictReader(f))[-1]
    with (run / "train_log.csv").open() as f:
        losses = [float(r["loss"]) for r in csv.DictReader(f)]
    ade, tde = float(final["ade"]), float(final["tde_16"])
    print(
        f"untrained ade {[round(m['ade'], 1) for m in untrained]}, tde_16 "
        f"{[round(m['tde_16'], 1) for m in untrained]}; trained ade {ade:.1f}, tde_16 {tde:.1f}; "
        f"loss {losses[0]:.3f} -> {losses[-1]:.3f}"
    )
    # Eight epochs on six scenes: changes that only alter float rounding (summation order
    # in a backward) move the final ade between 0.42 and 0.52 of the best untrained one
    # here, so the bound sits above that spread; no untrained draw comes near it.
    assert ade < 0.6 * best_ade, f"ade {ade:.1f} mm vs untrained {best_ade:.1f} mm"
    assert tde < best_tde - 3, f"tde_16 {tde:.1f} % vs untrained {best_tde:.1f} %"
    first, last = sum(losses[:10]) / 10, sum(losses[-10:]) / 10
    assert last < 0.85 * first, f"training loss {first:.3f} -> {last:.3f}"
