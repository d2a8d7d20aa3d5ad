"""``mvskit train CONFIG --data DIR --out RUN [--set k=v ...] [--resume]``.

Runs unchanged under ``torchrun --nproc_per_node N -m mvskit.cli train ...`` (data
parallel; ``train.batch_size`` stays the global batch).
"""

from __future__ import annotations

import argparse

from mvskit.cli.common import (
    CLIError,
    add_overrides,
    add_switch,
    command,
    output_folder,
    require_folder,
)

HELP = "train a network (checkpoints, logs and the resolved config go to --out)"
DESCRIPTION = (
    "Train the network a config describes on a dataset folder. Writes "
    "RUN/config.yaml, RUN/checkpoints/step_*.ckpt, RUN/model.ckpt (final), "
    "RUN/train_log.csv, RUN/val_log.csv and RUN/tensorboard/. Under torchrun "
    "(torchrun --nproc_per_node N -m mvskit.cli train ...) it trains data-parallel."
)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", metavar="CONFIG", help="preset name or YAML file")
    p.add_argument("--data", required=True, metavar="DIR", help="training dataset folder")
    p.add_argument(
        "--out", required=True, metavar="RUN", type=output_folder("--out"), help="run folder"
    )
    p.add_argument(
        "--val-data", metavar="DIR", help="validation dataset folder (default: data.val)"
    )
    p.add_argument("--kind", help="dataset layout instead of data.kind (e.g. mvsnet, dtu_train)")
    add_switch(p, "--resume", "continue from the newest checkpoint")
    add_switch(
        p, "--deterministic", "deterministic kernels (same as --set train.deterministic=true)"
    )
    p.add_argument("--device", help="cpu, cuda or cuda:N (default: cuda when available)")
    add_switch(p, "--no-progress", "no progress bar")
    add_overrides(p)


def _datasets(config, args: argparse.Namespace):
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.data import build_dataset
    from mvskit.kernel.config.jobs import DataConfig

    data = config.data or DataConfig()
    kind = args.kind or data.kind
    train_set = build_dataset(kind, args.data, **data.split_options("train"))
    val_set = None
    if args.val_data is not None:
        val_set = build_dataset(kind, args.val_data, **data.split_options("val"))
    elif data.val is not None:
        val_set = build_dataset(kind, args.data, **data.split_options("val"))
    return train_set, val_set


def train(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.data import collate
    from mvskit.data.check import require_clean
    from mvskit.kernel.config import load_config
    from mvskit.training.run import train as run_training

    require_folder(args.data, "--data")
    overrides = list(args.overrides)
    if args.deterministic:
        overrides.append("train.deterministic=true")
    config = load_config(args.config, overrides)
    if config.loss is None:
        raise CLIError(
            f"{args.config} has no 'loss:' section; training needs one "
            f"(e.g. --set loss.type=icg.cross_entropy)"
        )
    train_set, val_set = _datasets(config, args)
    print(f"training set: {train_set!r}")
    # every camera, depth range, pair and image size, before the run folder is written
    require_clean(train_set, "training set")
    if val_set is not None:
        print(f"validation set: {val_set!r}")
        require_clean(val_set, "validation set")
    result = run_training(
        config,
        train_set,
        args.out,
        val_set=val_set,
        collate=collate,
        resume=args.resume,
        device=args.device,
        progress=not args.no_progress,
    )
    print(f"done: {result.step} steps, checkpoint {result.checkpoint}")
    return 0


register = command("train", train, HELP, DESCRIPTION, arguments=_arguments)
