"""mvskit checkpoints, their model cards, and conversion of official ones.

An mvskit checkpoint holds the network's weights, its resolved config, a ``meta`` dict and
a model card, in one of two file formats:

- **safetensors** (``*.safetensors``): the weights as safetensors tensors; ``format``,
  ``version``, ``config``, ``meta`` and ``card`` as JSON strings in the header's metadata.
  Reading one never runs the unpickler.
- **torch** (any other name): a ``torch.save`` of a plain dict that loads with
  ``weights_only=True``::

      {"format": "mvskit.checkpoint", "version": 1,
       "config": <resolved config as plain data>, "model": <state_dict>,
       "meta": {...}, "card": {...}}

  Training checkpoints add ``optimizer``, ``scheduler``, ``rng`` and ``step`` entries, which
  only this format stores.

Readers tell the formats apart by their first bytes, not by the name. Files are written
atomically (temporary file, then rename). The card (:func:`build_card`) says where the
weights came from (training data and command, or the official file a converter read), the
last validation metrics, the mvskit, torch and plugin versions, and the SHA-256 of the
weights (:func:`weights_sha256`, the same for both formats).
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import platform
import re
import shlex
import struct
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import torch

from mvskit.kernel.config import config_differences, dump_config, load_config
from mvskit.kernel.registry import Registry, get_registry
from mvskit.kernel.slots import SLOTS, TOP_LEVEL
from mvskit.network.cascade import CascadeMVSNet
from mvskit.utils.atomic import atomic_path

FORMAT = "mvskit.checkpoint"
VERSION = 1
CARD_VERSION = 1
#: File names that :func:`save_checkpoint` writes in the safetensors format.
SAFETENSORS_SUFFIXES = (".safetensors",)
#: What a card says about the weights' story (the rest is computed when a file is written).
STORY_KEYS = ("origin", "training", "validation", "command")


class CheckpointError(Exception):
    """A file is not the checkpoint it was expected to be."""


# --------------------------------------------------------------------------- the card


def weights_sha256(state_dict: Mapping[str, Any]) -> str:
    """SHA-256 of a state dict, the same whichever format holds it.

    The digest covers, key by key in sorted order, the key, the dtype, the shape and the
    tensor's bytes (C order, the machine's byte order)::

        for key in sorted(state): sha.update(f"{key}\\0{dtype}\\0{shape}\\0") + raw bytes
    """
    sha = hashlib.sha256()
    for key in sorted(state_dict):
        value = state_dict[key]
        if not isinstance(value, torch.Tensor):
            sha.update(f"{key}\0{type(value).__name__}\0{value!r}\0".encode())
            continue
        t = value.detach().cpu().contiguous()
        shape = "x".join(str(n) for n in t.shape)
        sha.update(f"{key}\0{str(t.dtype).removeprefix('torch.')}\0{shape}\0".encode())
        sha.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return sha.hexdigest()


def command_line(argv: list[str] | None = None) -> str:
    """The command line of this process, as a user would type it (``mvskit train ...``
    for the command line, ``python script.py ...`` otherwise)."""
    argv = list(sys.argv if argv is None else argv)
    if not argv:
        return ""
    first = Path(argv[0])
    if first.name == "mvskit" or (first.name == "__main__.py" and first.parent.name == "cli"):
        return shlex.join(["mvskit", *argv[1:]])
    return shlex.join([Path(sys.executable).name, *argv])


def _version(distribution: str) -> str:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return "unknown"


def _components(config: Mapping[str, Any]) -> dict[str, str]:
    """``{config key: component name}`` of a dumped config."""
    model = config.get("model") or {}
    found: dict[str, str] = {}
    for slot in SLOTS:
        choice = model.get(slot.name)
        if isinstance(choice, Mapping) and "type" in choice:
            found[slot.name] = str(choice["type"])
    for key in TOP_LEVEL:
        choice = config.get(key)
        if isinstance(choice, Mapping) and "type" in choice:
            found[key] = str(choice["type"])
    return found


def _plugin_versions(config: Mapping[str, Any], registry: Registry | None) -> dict[str, str]:
    """``{distribution: version}`` of the plugins whose components ``config`` uses."""
    registry = registry or get_registry()
    kinds = {slot.name: slot.kind for slot in SLOTS} | dict(TOP_LEVEL)
    versions: dict[str, str] = {}
    for key, name in _components(config).items():
        try:
            plugin = registry.get(kinds[key], name).plugin
        except Exception:  # a component this installation does not know: still describe
            versions.setdefault(f"<unknown: {name}>", "not installed")
            continue
        versions[plugin.distribution] = plugin.version
    return dict(sorted(versions.items()))


def build_card(
    config: Mapping[str, Any],
    state_dict: Mapping[str, Any],
    story: Mapping[str, Any] | None = None,
    *,
    registry: Registry | None = None,
) -> dict[str, Any]:
    """The model card of a checkpoint.

    ``story`` gives what only the writer knows (:data:`STORY_KEYS`): ``origin`` (a dict
    with a ``kind``: ``trained``, ``converted`` or ``saved``, and what else says where the
    weights came from), ``training`` (data, steps), ``validation`` (metrics) and
    ``command`` (default: this process's :func:`command_line`). The network summary, the
    versions and the weights' digest are computed here.
    """
    story = dict(story or {})
    model = config.get("model") or {}
    tensors = [v for v in state_dict.values() if isinstance(v, torch.Tensor)]
    card: dict[str, Any] = {
        "card_version": CARD_VERSION,
        "created": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "network": {
            "name": config.get("name"),
            "description": config.get("description"),
            "num_stages": model.get("num_stages"),
            "head": model.get("head"),
            "components": _components(config),
        },
        "origin": dict(story.get("origin") or {"kind": "saved"}),
        "training": story.get("training"),
        "validation": dict(story.get("validation") or {}),
        "command": story.get("command", command_line()),
        "versions": {
            "mvskit": _version("mvskit"),
            "torch": str(torch.__version__),
            "python": platform.python_version(),
            "plugins": _plugin_versions(config, registry),
        },
        "weights": {
            "sha256": weights_sha256(state_dict),
            "tensors": len(tensors),
            "elements": sum(t.numel() for t in tensors),
            "dtypes": sorted({str(t.dtype).removeprefix("torch.") for t in tensors}),
        },
    }
    return card


def inferred_card(data: Mapping[str, Any]) -> dict[str, Any]:
    """The card of a checkpoint written before mvskit stored cards: what its ``meta`` and
    training state tell (``origin.inferred`` is true; versions are those of *this*
    installation, not of the writer)."""
    meta = dict(data.get("meta") or {})
    origin: dict[str, Any]
    if "converted_from" in meta:
        origin = {"kind": "converted", "format": meta["converted_from"]}
        for key in ("source_file", "source_sha256", "official_epoch"):
            if key in meta:
                origin[key.removeprefix("source_")] = meta[key]
    elif "step" in data:
        origin = {"kind": "trained"}
    else:
        origin = {"kind": "saved", **({"untrained": True} if meta.get("untrained") else {})}
    origin["inferred"] = True
    training = None
    if "step" in data:
        training = {"step": int(data["step"]), "epoch": data.get("epoch")}
    story = {
        "origin": origin,
        "training": training,
        "validation": data.get("validation") or {},
        "command": None,
    }
    card = build_card(data["config"], data["model"], story)
    card["created"] = None
    return card


# --------------------------------------------------------------------------- writing


def _file_format(path: Path, fmt: str | None) -> str:
    if fmt is None:
        return "safetensors" if path.suffix.lower() in SAFETENSORS_SUFFIXES else "torch"
    if fmt not in ("safetensors", "torch"):
        raise ValueError(f"checkpoint format must be 'safetensors' or 'torch', got {fmt!r}")
    return fmt


def save_checkpoint(
    path: str | Path,
    payload: dict[str, Any],
    *,
    story: Mapping[str, Any] | None = None,
    format: str | None = None,
    registry: Registry | None = None,
) -> Path:
    """Atomically writes ``payload`` (``config``, ``model``, ``meta``, ...) with its card.

    Args:
        story: the card's :data:`STORY_KEYS` (default: those of ``payload["card"]``, if any,
            else a card saying the weights were saved from Python).
        format: ``safetensors`` or ``torch``; default ``safetensors`` for a ``.safetensors``
            name, else ``torch``. Only the torch format stores training state.
    """
    path = Path(path)
    fmt = _file_format(path, format)
    for key in ("config", "model"):
        if key not in payload:
            raise CheckpointError(f"{path}: a checkpoint needs '{key}'")
    if story is None:
        old = payload.get("card") or {}
        story = {k: old[k] for k in STORY_KEYS if k in old}
    card = build_card(payload["config"], payload["model"], story, registry=registry)
    data = {"format": FORMAT, "version": VERSION, **payload, "card": card}
    data.setdefault("meta", {})
    with atomic_path(path) as tmp:
        if fmt == "torch":
            torch.save(data, tmp)
        else:
            _write_safetensors(tmp, data, path)
    return path


def _write_safetensors(tmp: Path, data: dict[str, Any], path: Path) -> None:
    # lazy: safetensors is needed only where such a file is read or written
    from safetensors.torch import save_file

    header: dict[str, str] = {}
    for key, value in data.items():
        if key == "model":
            continue
        try:
            header[key] = json.dumps(value, allow_nan=True)
        except TypeError:
            raise CheckpointError(
                f"{path}: '{key}' cannot be stored in a safetensors checkpoint (only "
                f"weights and plain data can); the torch format stores training state: "
                f"use a name that does not end in .safetensors"
            ) from None
    tensors: dict[str, torch.Tensor] = {}
    storages: set[int] = set()
    for key, value in data["model"].items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"{path}: state-dict entry {key!r} is not a tensor")
        t = value.detach().cpu()
        storage = t.untyped_storage()
        whole = storage.nbytes() == t.numel() * t.element_size()
        if not t.is_contiguous() or not whole or storage.data_ptr() in storages:
            t = t.clone(memory_format=torch.contiguous_format)
        storages.add(t.untyped_storage().data_ptr())
        tensors[key] = t
    save_file(tensors, str(tmp), metadata=header)


def save_network(
    network: CascadeMVSNet,
    path: str | Path,
    meta: Mapping[str, Any] | None = None,
    *,
    story: Mapping[str, Any] | None = None,
    format: str | None = None,
    **extra: Any,
) -> Path:
    """Writes the network's weights, resolved config and card (safetensors for a
    ``.safetensors`` name, else the torch format)."""
    return save_checkpoint(
        path,
        {
            "config": dump_config(network.config),
            "model": network.state_dict(),
            "meta": dict(meta or {}),
            **extra,
        },
        story=story,
        format=format,
    )


# --------------------------------------------------------------------------- reading


def file_format(path: str | Path) -> str:
    """``safetensors``, ``torch`` (zip or legacy pickle container) or ``unknown``, from
    the file's first bytes."""
    with open(path, "rb") as f:
        head = f.read(9)
        size = f.seek(0, 2)
    if head[:4] == b"PK\x03\x04" or head[:1] == b"\x80":
        return "torch"
    if len(head) == 9 and head[8:9] == b"{":
        (n,) = struct.unpack("<Q", head[:8])
        if 0 < n < 2**40 and size > 8:  # a cut-off file is still one, and says so on reading
            return "safetensors"
    return "unknown"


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


def read_safetensors_file(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """``(tensors, header metadata)`` of a safetensors file (no unpickling)."""
    # lazy: safetensors is needed only where such a file is read or written
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            header = dict(f.metadata() or {})
            tensors = {key: f.get_tensor(key) for key in f.keys()}  # noqa: SIM118
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{path} is not a readable safetensors file: {exc}") from None
    return tensors, header


def _read_safetensors_checkpoint(path: Path) -> dict[str, Any]:
    tensors, header = read_safetensors_file(path)
    if header.get("format") != json.dumps(FORMAT):
        raise CheckpointError(
            f"{path} is a safetensors file with {len(tensors)} tensors but not an mvskit "
            f"checkpoint (its header has no 'format: {FORMAT}' entry, so no config to build "
            f"the network from)"
        )
    data: dict[str, Any] = {}
    for key, text in header.items():
        try:
            data[key] = json.loads(text)
        except json.JSONDecodeError as exc:
            raise CheckpointError(f"{path}: header entry {key!r} is not JSON: {exc}") from None
    data["model"] = tensors
    return data


def read_checkpoint_file(path: str | Path) -> Any:
    """The contents of a checkpoint file in either format (safetensors: a dict rebuilt
    from the header; torch: whatever ``torch.load(..., weights_only=True)`` returns)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    if file_format(path) == "safetensors":
        return _read_safetensors_checkpoint(path)
    return read_torch_file(path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Reads an mvskit checkpoint (either format) and checks its format; a file without a
    card gets :func:`inferred_card`."""
    data = read_checkpoint_file(path)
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
    if not isinstance(data.get("card"), dict):
        data["card"] = inferred_card(data)
    return data


def read_card(path: str | Path) -> dict[str, Any]:
    """The model card of a checkpoint (inferred for files written before cards)."""
    return dict(load_checkpoint(path)["card"])


def verify_card(data: Mapping[str, Any]) -> bool:
    """Whether the weights of a loaded checkpoint have the card's SHA-256."""
    expected = (data.get("card") or {}).get("weights", {}).get("sha256")
    return expected == weights_sha256(data["model"])


# --------------------------------------------------------------------------- fitting weights


def _where(key: str) -> str:
    """The config path a state-dict key belongs to, e.g. ``model.regularizer (stage 2)``."""
    parts = key.split(".")
    slots = {f"{s.name}s": s.name for s in SLOTS if s.per_stage}
    if parts[0] in slots and len(parts) > 1 and parts[1].isdigit():
        return f"model.{slots[parts[0]]} (stage {int(parts[1]) + 1})"
    if parts[0] == "shared" and len(parts) > 1:
        return f"shared module {parts[1]}"
    return f"model.{parts[0]}"


def _stages(keys: Iterable[str]) -> set[int]:
    return {
        int(k.split(".")[1])
        for k in keys
        if k.split(".")[0].endswith("s") and len(k.split(".")) > 1 and k.split(".")[1].isdigit()
    }


def _first(keys: list[str], n: int = 3) -> str:
    more = f" and {len(keys) - n} more" if len(keys) > n else ""
    return ", ".join(keys[:n]) + more


def _shape(t: Any) -> str:
    return "x".join(str(n) for n in getattr(t, "shape", ())) or "scalar"


def weights_mismatch(
    network: CascadeMVSNet,
    state_dict: Mapping[str, Any],
    stored_config: Mapping[str, Any] | None = None,
) -> str | None:
    """A short summary of why ``state_dict`` does not fit ``network`` (``None`` if it
    does): counts and the first keys of each kind of mismatch, and the config field that
    most likely differs."""
    ours = network.state_dict()
    missing = [k for k in ours if k not in state_dict]
    unexpected = [k for k in state_dict if k not in ours]
    shapes = [
        k
        for k in ours
        if k in state_dict and tuple(getattr(state_dict[k], "shape", ())) != tuple(ours[k].shape)
    ]
    if not (missing or unexpected or shapes):
        return None
    parts = []
    if missing:
        parts.append(f"{len(missing)} missing ({_first(missing)})")
    if unexpected:
        parts.append(f"{len(unexpected)} unexpected ({_first(unexpected)})")
    if shapes:
        shown = [
            f"{k}: {_shape(state_dict[k])} in the file, {_shape(ours[k])} in the network"
            for k in shapes
        ]
        parts.append(f"{len(shapes)} of another shape ({_first(shown, 2)})")
    summary = f"{len(state_dict)} weights in the file, {len(ours)} in the network: " + "; ".join(
        parts
    )
    cause = _cause(network, state_dict, stored_config, missing, unexpected, shapes)
    return f"{summary}. Most likely cause: {cause}"


def _cause(
    network: CascadeMVSNet,
    state_dict: Mapping[str, Any],
    stored_config: Mapping[str, Any] | None,
    missing: list[str],
    unexpected: list[str],
    shapes: list[str],
) -> str:
    if stored_config is not None:
        differences = config_differences(
            dict(stored_config.get("model") or {}), dump_config(network.config)["model"]
        )
        if differences:
            theirs_model = dict(stored_config.get("model") or {})
            ours_model = dump_config(network.config)["model"]
            replaced = [d.removesuffix(".type") for d in differences if d.endswith(".type")]
            named = [
                f"model.{slot} ({(theirs_model.get(slot) or {}).get('type')} in the file, "
                f"{(ours_model.get(slot) or {}).get('type')} in the network)"
                for slot in replaced
            ]
            named += [
                f"model.{d}"
                for d in differences
                if not any(d.startswith(r + ".") for r in replaced)
            ]
            more = f" (and {len(named) - 4} more)" if len(named) > 4 else ""
            return f"the file's config and the network's differ in {', '.join(named[:4])}{more}"
    theirs, ours = _stages(state_dict), _stages(network.state_dict())
    if theirs and ours and theirs != ours:
        return (
            f"model.num_stages: the file has weights for {max(theirs) + 1} stages, the "
            f"network {max(ours) + 1}"
        )
    names = _components(dump_config(network.config))
    where: dict[str, None] = {}
    for key in shapes + missing + unexpected:
        where.setdefault(_where(key).split(" (")[0], None)
    described = []
    for w in list(where)[:3]:
        slot = w.removeprefix("model.")
        described.append(f"{w} ({names[slot]})" if slot in names else w)
    return (
        f"the settings of {', '.join(described)}: the weights were made with other values "
        f"(e.g. channels, groups or hypotheses) or another component"
    )


def fit_weights(
    network: CascadeMVSNet,
    state_dict: Mapping[str, Any],
    source: str | Path,
    *,
    stored_config: Mapping[str, Any] | None = None,
    what: str = "the weights",
) -> None:
    """Loads ``state_dict`` into ``network`` strictly; a mismatch raises one short
    :class:`CheckpointError` (:func:`weights_mismatch`), not torch's key lists."""
    problem = weights_mismatch(network, state_dict, stored_config)
    if problem is not None:
        raise CheckpointError(f"{source}: {what} do not fit the config: {problem}")
    try:
        network.load_state_dict(dict(state_dict), strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()
        raise CheckpointError(
            f"{source}: {what} do not fit the config: {first[-1] if first else exc}"
        ) from None


def load_network(
    path: str | Path,
    *,
    map_location: str | torch.device = "cpu",
    registry: Registry | None = None,
    eval: bool = True,
) -> CascadeMVSNet:
    """Builds the network a checkpoint (either format) describes and loads its weights
    (strictly)."""
    data = load_checkpoint(path)
    config = load_config(data["config"], registry=registry)
    network = CascadeMVSNet(config, registry=registry)
    fit_weights(network, data["model"], path)
    network.to(map_location)
    return network.eval() if eval else network


def load_weights(network: CascadeMVSNet, path: str | Path) -> CascadeMVSNet:
    """Loads the weights of the checkpoint at ``path`` into an already built ``network``
    (of the same architecture; a mismatch names the config fields that differ)."""
    data = load_checkpoint(path)
    fit_weights(network, data["model"], path, stored_config=data["config"])
    return network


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
    """What a converter returns: the mvskit config (plain data) and state dict.

    ``origin`` goes into the card's ``origin`` (where the weights came from: the official
    project, its repository, the script that wrote the container); ``meta`` into the
    checkpoint's ``meta``.
    """

    config: dict[str, Any]
    state_dict: dict[str, Any]
    notices: list[str] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    origin: dict[str, Any] = field(default_factory=dict)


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


def official_weights(checkpoint: Any, model: str, marker: str) -> tuple[dict[str, Any], set[str]]:
    """The state dict of an official checkpoint of ``model`` (``"an ICG-MVSNet"``, with its
    article) and its names without a data-parallel ``module.`` prefix; refused unless some
    name starts with ``marker``, the prefix only that model's weights have."""
    state = official_state_dict(checkpoint, f"the {model.split(' ', 1)[-1]} checkpoint")
    names = {k.removeprefix("module.") for k in state}
    if not any(k.startswith(marker) for k in names):
        raise CheckpointError(f"not {model} checkpoint: it has no {marker}* weights")
    return state, names


@dataclass(frozen=True)
class OfficialOrigin:
    """Where a converter's weights come from, for the model card: the project, its
    repository, and the official script that wrote such checkpoints."""

    project: str
    repository: str
    written_by: str

    def to_dict(self) -> dict[str, str]:
        return dataclasses.asdict(self)


def converted_checkpoint(
    checkpoint: Any,
    state: Mapping[str, Any],
    key_map: KeyMap,
    preset: str,
    overrides: Iterable[str] = (),
    *,
    origin: OfficialOrigin | Mapping[str, Any] | None = None,
) -> ConvertedCheckpoint:
    """What a converter returns: ``state`` mapped through ``key_map``, on the config of
    ``preset`` with ``overrides``; the official epoch, when the container has one, goes to
    the checkpoint's meta (``official_epoch``). ``origin`` (e.g. ``{"project": ...,
    "repository": ..., "written_by": ...}``) goes to the card, with the preset and the
    settings read off the weights."""
    overrides = list(overrides)
    config = load_config(preset, overrides)
    mapped, notices = key_map.apply(state)
    meta: dict[str, Any] = {}
    if isinstance(checkpoint, Mapping) and "epoch" in checkpoint:
        meta["official_epoch"] = int(checkpoint["epoch"])
    given = origin.to_dict() if isinstance(origin, OfficialOrigin) else dict(origin or {})
    card_origin = {**given, "preset": preset}
    if overrides:
        card_origin["read_off_the_weights"] = overrides
    return ConvertedCheckpoint(
        config=dump_config(config),
        state_dict=mapped,
        notices=notices,
        meta=meta,
        origin=card_origin,
    )


def official_converter(
    model: str, marker: str, key_map: KeyMap, preset: str, origin: OfficialOrigin
) -> Callable[[Any], ConvertedCheckpoint]:
    """The converter of an official ``model`` (``"an ICG-MVSNet"``, with its article) whose
    settings all come from ``preset``: the state dict, refused unless a name starts with
    ``marker`` (:func:`official_weights`), mapped through ``key_map`` onto ``preset``
    (:func:`converted_checkpoint`). A converter that reads settings off the weights calls
    those two itself."""

    def convert(checkpoint: Any) -> ConvertedCheckpoint:
        state, _ = official_weights(checkpoint, model, marker)
        return converted_checkpoint(checkpoint, state, key_map, preset, origin=origin)

    convert.__doc__ = f"Maps an official {model.split(' ', 1)[-1]} checkpoint onto ``{preset}``."
    return convert


def convert_checkpoint(
    fmt: str,
    src: str | Path,
    dst: str | Path,
    *,
    config: Any = None,
    overrides: Iterable[str] = (),
    trained_on: str | None = None,
    format: str | None = None,
    registry: Registry | None = None,
) -> tuple[Path, list[str]]:
    """Converts an official checkpoint into an mvskit checkpoint at ``dst``.

    Args:
        fmt: the converter's name, e.g. ``icg-official``.
        config: optional config (preset, path or mapping) replacing the converter's default.
        overrides: ``dotted.key=value`` overrides of that config.
        trained_on: what the official weights were trained on, for the card (an official
            container does not record it).
        format: ``safetensors`` or ``torch`` (default: from ``dst``'s name).

    Returns:
        ``(dst, notices)``.
    """
    registry = registry or get_registry()
    entry = registry.converter(fmt)
    raw = read_torch_file(src, "checkpoint")
    converted = entry.fn(raw)
    overrides = list(overrides)
    cfg = load_config(
        config if config is not None else converted.config, overrides, registry=registry
    )
    network = CascadeMVSNet(cfg, registry=registry)
    stored = converted.config if (config is not None or overrides) else None
    fit_weights(network, converted.state_dict, src, stored_config=stored, what="converted weights")
    digest = hashlib.sha256(Path(src).read_bytes()).hexdigest()
    meta = {
        "converted_from": fmt,
        "source_file": Path(src).name,
        "source_sha256": digest,
        **converted.meta,
    }
    origin: dict[str, Any] = {
        "kind": "converted",
        "format": fmt,
        "converter": f"{entry.plugin.distribution} {entry.plugin.version}",
        "description": entry.description,
        **converted.origin,
        "file": Path(src).name,
        "sha256": digest,
        "trained_on": trained_on or "not recorded in the official container",
    }
    if "official_epoch" in converted.meta:
        origin["official_epoch"] = converted.meta["official_epoch"]
    if config is not None or overrides:
        origin["config"] = {"config": str(config) if config is not None else None, "set": overrides}
    save_network(network, dst, meta=meta, story={"origin": origin}, format=format)
    return Path(dst), converted.notices
