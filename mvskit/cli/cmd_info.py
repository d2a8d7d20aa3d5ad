"""``mvskit info CHECKPOINT``: the model card of a checkpoint or an exported ONNX model."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mvskit.cli.common import add_switch, command, print_json

HELP = (
    "print the model card of a checkpoint: origin, training data and command, "
    "validation metrics, versions, weights digest"
)
DESCRIPTION = (
    "Print the model card stored in an mvskit checkpoint (safetensors or "
    "torch format) and check the weights against the card's SHA-256 (a checkpoint error "
    "when they differ), or the card an ONNX model exported by `mvskit export` carries."
)


def _text(value: Any) -> str:
    if isinstance(value, dict):
        return ", ".join(f"{k} {_text(v)}" for k, v in value.items())
    if isinstance(value, list | tuple):
        return ", ".join(_text(v) for v in value)
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def card_lines(card: dict[str, Any], *, path: str, fmt: str, size: int) -> list[tuple[str, str]]:
    """``(label, text)`` rows of a card, in the order ``mvskit info`` prints them."""
    rows: list[tuple[str, str]] = [("file", f"{path} ({fmt}, {size / 2**20:.1f} MiB)")]
    net = card.get("network") or {}
    parts = [f"{net.get('num_stages')} stages"]
    parts += [f"{slot} {name}" for slot, name in (net.get("components") or {}).items()]
    if net.get("head"):
        parts.append(f"head {net['head']}")
    rows.append(("network", f"{net.get('name') or '(unnamed)'}: " + ", ".join(parts)))
    if net.get("description"):
        rows.append(("", str(net["description"])))
    origin = dict(card.get("origin") or {})
    kind = origin.pop("kind", "unknown")
    inferred = origin.pop("inferred", False)
    label = {"trained": "trained", "converted": "converted", "saved": "saved"}.get(kind, kind)
    rows.append(
        ("origin", label + (" (inferred: the file predates model cards)" if inferred else ""))
    )
    for key, value in origin.items():
        rows.append((f"  {key}", _text(value)))
    training = dict(card.get("training") or {})
    data = training.pop("data", None)
    if data:
        rows.append(("data", _text(data)))
    if training:
        rows.append(("training", _text({k: v for k, v in training.items() if v is not None})))
    validation = card.get("validation") or {}
    rows.append(("validation", _text(validation) if validation else "none recorded"))
    if card.get("command"):
        rows.append(("command", str(card["command"])))
    versions = dict(card.get("versions") or {})
    plugins = versions.pop("plugins", {}) or {}
    text = ", ".join(f"{k} {v}" for k, v in versions.items())
    if plugins:
        text += "; plugins " + ", ".join(f"{k} {v}" for k, v in plugins.items())
    rows.append(("versions", text))
    weights = card.get("weights") or {}
    if weights:
        rows.append(
            (
                "weights",
                f"{weights.get('tensors')} tensors, {weights.get('elements', 0):,} "
                f"values ({', '.join(weights.get('dtypes', []))})",
            )
        )
        rows.append(("sha256", str(weights.get("sha256"))))
    if card.get("created"):
        rows.append(("created", str(card["created"])))
    return rows


def info(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.network.checkpoint import (
        CheckpointError,
        file_format,
        load_checkpoint,
        verify_card,
    )

    path = Path(args.checkpoint)
    ok: bool | None = None
    if path.suffix.lower() == ".onnx":
        # lazy: onnx is needed only for exported models
        from mvskit.export import read_onnx_metadata

        meta = read_onnx_metadata(path)
        card, fmt, config = meta["card"], "onnx", meta["config"]
    else:
        data = load_checkpoint(path)
        card, fmt, config = data["card"], file_format(path), data["config"]
        ok = None if args.no_verify else verify_card(data)
    if args.config:
        # lazy: a command imports its job's packages only when it runs (fast --help)
        import yaml

        print(yaml.safe_dump(config, sort_keys=False), end="")
        return 0
    if args.json:
        print_json(card)
    else:
        rows = card_lines(card, path=str(path), fmt=fmt, size=path.stat().st_size)
        width = max(len(label) for label, _ in rows)
        for label, text in rows:
            print(f"{label.ljust(width)}  {text}".rstrip())
    if ok is False:
        raise CheckpointError(
            f"{path}: the weights do not have the SHA-256 of the card: the file was "
            f"changed after it was written"
        )
    if ok and not args.json:
        print(f"{'':{width}}  (the weights match this digest)")
    return 0


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "checkpoint", metavar="CHECKPOINT", help="mvskit checkpoint or exported .onnx model"
    )
    add_switch(p, "--json", "print the card as JSON")
    add_switch(p, "--config", "print the resolved config (YAML)")
    add_switch(p, "--no-verify", "do not hash the weights to check the card")


register = command("info", info, HELP, DESCRIPTION, arguments=_arguments)
