"""mvskit checkpoints and conversion of official ones.

An mvskit checkpoint is a ``torch.save`` of a plain dict (loadable with
``weights_only=True``)::

    {"format": "mvskit.checkpoint", "version": 1,
     "config": <resolved config as plain data>,
     "model": <state_dict>,
     "meta": {...}}

Training checkpoints add ``optimizer``, ``scheduler``, ``rng`` and ``step`` entries. Files
are written atomically (temporary file, then rename).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from mvskit.kernel.config import dump_config, load_config
from mvskit.kernel.registry import Registry, get_registry
from mvskit.network.cascade import CascadeMVSNet
from mvskit.utils.atomic import atomic_path

FORMAT = "mvskit.checkpoint"
VERSION = 1


class CheckpointError(Exception):
    """A file is not the checkpoint it was expected to be."""


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Atomically writes ``payload`` (adds ``format`` and ``version``)."""
    path = Path(path)
    data = {"format": FORMAT, "version": VERSION, **payload}
    with atomic_path(path) as tmp:
        torch.save(data, tmp)
    return path


def save_network(
    network: CascadeMVSNet, path: str | Path, meta: Mapping[str, Any] | None = None, **extra: Any
) -> Path:
    """Writes the network's weights and resolved config."""
    return save_checkpoint(
        path,
        {
            "config": dump_config(network.config),
            "model": network.state_dict(),
            "meta": dict(meta or {}),
            **extra,
        },
    )


def read_torch_file(path: str | Path, what: str = "checkpoint") -> Any:
    """``torch.load(path, weights_only=True)`` with errors that name the file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such {what} file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(
            f"{path} is not a PyTorch {what} that loads with "
            f"weights_only=True: {type(exc).__name__}: {exc}"
        ) from None


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Reads an mvskit checkpoint and checks its format."""
    data = read_torch_file(path)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        hint = ""
        if isinstance(data, dict) and "model" in data:
            hint = (
                " It looks like an official checkpoint: convert it with "
                "`mvskit convert --from <format> IN OUT` (formats: `mvskit convert --list`)."
            )
        raise CheckpointError(
            f"{path} is not an mvskit checkpoint (no 'format: {FORMAT}' entry).{hint}"
        )
    if data.get("version", 0) > VERSION:
        raise CheckpointError(
            f"{path} has checkpoint version {data['version']}, newer than "
            f"this mvskit understands ({VERSION})"
        )
    for key in ("config", "model"):
        if key not in data:
            raise CheckpointError(f"{path}: mvskit checkpoint without '{key}'")
    return data


def load_network(
    path: str | Path,
    *,
    map_location: str | torch.device = "cpu",
    registry: Registry | None = None,
    eval: bool = True,
) -> CascadeMVSNet:
    """Builds the network a checkpoint describes and loads its weights (strictly)."""
    data = load_checkpoint(path)
    config = load_config(data["config"], registry=registry)
    network = CascadeMVSNet(config, registry=registry)
    try:
        network.load_state_dict(data["model"], strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: weights do not fit the stored config: {exc}") from None
    network.to(map_location)
    return network.eval() if eval else network


# --------------------------------------------------------------------------- conversion

Replacement = str | Callable[[re.Match[str]], str]


@dataclass
class KeyMap:
    """An explicit table from official state-dict keys to mvskit keys.

    ``rules`` are ``(pattern, replacement)`` pairs; each key must fully match exactly one
    pattern. ``drop`` patterns name keys that are deliberately discarded (reported as a
    notice). A leading ``module.`` (DataParallel) is stripped first.
    """

    rules: list[tuple[str, Replacement]]
    drop: list[tuple[str, str]] = field(default_factory=list)

    def map_key(self, key: str) -> str | None:
        """The mvskit key of ``key``, or ``None`` if it is dropped."""
        key = key.removeprefix("module.")
        for pattern, _why in self.drop:
            if re.fullmatch(pattern, key):
                return None
        hits = [(p, r) for p, r in self.rules if re.fullmatch(p, key)]
        if not hits:
            raise CheckpointError(f"state-dict key {key!r} matches no rule of the key map")
        if len(hits) > 1:
            raise CheckpointError(
                f"state-dict key {key!r} matches several rules: {[p for p, _ in hits]}"
            )
        pattern, repl = hits[0]
        match = re.fullmatch(pattern, key)
        assert match is not None
        return repl(match) if callable(repl) else match.expand(repl)

    def apply(self, state_dict: Mapping[str, Any]) -> tuple[dict[str, Any], list[str]]:
        """``(mapped state dict, notices)``."""
        out: dict[str, Any] = {}
        origin: dict[str, str] = {}
        dropped: dict[str, list[str]] = {}
        for key, value in state_dict.items():
            new = self.map_key(key)
            if new is None:
                why = next(w for p, w in self.drop if re.fullmatch(p, key.removeprefix("module.")))
                dropped.setdefault(why, []).append(key)
                continue
            if new in out:
                raise CheckpointError(
                    f"official keys {origin[new]!r} and {key!r} both map to {new!r}"
                )
            out[new] = value
            origin[new] = key
        notices = [
            f"dropped {len(keys)} keys ({why}), e.g. {keys[0]}" for why, keys in dropped.items()
        ]
        return out, notices


@dataclass
class ConvertedCheckpoint:
    """What a converter returns: the mvskit config (plain data) and state dict."""

    config: dict[str, Any]
    state_dict: dict[str, Any]
    notices: list[str] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)


def official_state_dict(checkpoint: Any, source: str) -> dict[str, Any]:
    """The state dict inside an official training container (``{"model": ...}``) or a
    bare state dict."""
    if isinstance(checkpoint, Mapping):
        inner = checkpoint.get("model", checkpoint.get("state_dict", checkpoint))
        if (
            isinstance(inner, Mapping)
            and inner
            and all(isinstance(v, torch.Tensor) for v in inner.values())
        ):
            return dict(inner)
    raise CheckpointError(
        f"{source} holds no state dict: expected a dict with a 'model' "
        f"entry mapping names to tensors (the official training container)"
    )


def converted_checkpoint(
    checkpoint: Any,
    state: Mapping[str, Any],
    key_map: KeyMap,
    preset: str,
    overrides: Iterable[str] = (),
) -> ConvertedCheckpoint:
    """What a converter returns: ``state`` mapped through ``key_map``, on the config of
    ``preset`` with ``overrides``; the official epoch, when the container has one, goes to
    the checkpoint's meta (``official_epoch``)."""
    config = load_config(preset, list(overrides))
    mapped, notices = key_map.apply(state)
    meta: dict[str, Any] = {}
    if isinstance(checkpoint, Mapping) and "epoch" in checkpoint:
        meta["official_epoch"] = int(checkpoint["epoch"])
    return ConvertedCheckpoint(
        config=dump_config(config), state_dict=mapped, notices=notices, meta=meta
    )


def convert_checkpoint(
    fmt: str,
    src: str | Path,
    dst: str | Path,
    *,
    config: Any = None,
    overrides: Iterable[str] = (),
    registry: Registry | None = None,
) -> tuple[Path, list[str]]:
    """Converts an official checkpoint into an mvskit checkpoint at ``dst``.

    Args:
        fmt: the converter's name, e.g. ``icg-official``.
        config: optional config (preset, path or mapping) replacing the converter's default.
        overrides: ``dotted.key=value`` overrides of that config.

    Returns:
        ``(dst, notices)``.
    """
    registry = registry or get_registry()
    entry = registry.converter(fmt)
    raw = read_torch_file(src, "checkpoint")
    converted = entry.fn(raw)
    cfg = load_config(
        config if config is not None else converted.config, list(overrides), registry=registry
    )
    network = CascadeMVSNet(cfg, registry=registry)
    try:
        result = network.load_state_dict(converted.state_dict, strict=False)
    except RuntimeError as exc:
        raise CheckpointError(f"{src}: converted weights do not fit the config: {exc}") from None
    problems = []
    if result.missing_keys:
        problems.append(f"missing {len(result.missing_keys)} keys, e.g. {result.missing_keys[:3]}")
    if result.unexpected_keys:
        problems.append(
            f"unexpected {len(result.unexpected_keys)} keys, e.g. {result.unexpected_keys[:3]}"
        )
    if problems:
        raise CheckpointError(
            f"{src}: converted weights do not fit the config: " + "; ".join(problems)
        )
    digest = hashlib.sha256(Path(src).read_bytes()).hexdigest()
    meta = {
        "converted_from": fmt,
        "source_file": Path(src).name,
        "source_sha256": digest,
        **converted.meta,
    }
    save_network(network, dst, meta=meta)
    return Path(dst), converted.notices
