"""The official ICG-MVSNet key map and the converter's errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from mvskit_icg.convert import KEY_MAP

import mvskit
from mvskit.network.checkpoint import CheckpointError, convert_checkpoint, load_checkpoint
from tests.parity.conftest import fixture_dir


def _official_like_state(net: mvskit.CascadeMVSNet) -> dict[str, torch.Tensor]:
    """An official-layout state dict made by inverting the key map on mvskit's keys."""
    ours = net.state_dict()
    manifest = json.loads((fixture_dir("icg_mvsnet") / "state_dict_manifest.json").read_text())
    out = {}
    for entry in manifest["entries"]:
        out[entry["key"]] = torch.zeros(entry["shape"], dtype=getattr(torch, entry["dtype"]))
    assert set(KEY_MAP.map_key(k) for k in out) == set(ours)
    return out


def test_key_map_is_a_bijection_onto_the_network() -> None:
    manifest = json.loads((fixture_dir("icg_mvsnet") / "state_dict_manifest.json").read_text())
    net = mvskit.build_network("icg_mvsnet")
    ours = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    mapped = {}
    for entry in manifest["entries"]:
        new = KEY_MAP.map_key(entry["key"])
        assert new is not None and new not in mapped, entry["key"]
        mapped[new] = tuple(entry["shape"])
    assert mapped == ours
    assert len(mapped) == manifest["num_keys"]


def test_module_prefix_is_tolerated(tmp_path: Path) -> None:
    net = mvskit.build_network("icg_mvsnet")
    state = {f"module.{k}": v for k, v in _official_like_state(net).items()}
    torch.save({"epoch": 3, "model": state}, tmp_path / "dp.ckpt")
    out, _ = convert_checkpoint("icg-official", tmp_path / "dp.ckpt", tmp_path / "out.ckpt")
    data = load_checkpoint(out)
    assert data["meta"]["official_epoch"] == 3
    assert data["config"]["model"]["aggregator"]["type"] == "icg.cva"


def test_not_a_checkpoint(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(CheckpointError, match="junk.pth is not a PyTorch checkpoint"):
        convert_checkpoint("icg-official", junk, tmp_path / "out.ckpt")
    assert not (tmp_path / "out.ckpt").exists()


def test_wrong_kind_of_checkpoint(tmp_path: Path) -> None:
    torch.save(
        {"model": {"feature.conv0.0.conv.weight": torch.zeros(8, 3, 3, 3)}}, tmp_path / "mvster.pth"
    )
    with pytest.raises(CheckpointError, match="not an ICG-MVSNet checkpoint"):
        convert_checkpoint("icg-official", tmp_path / "mvster.pth", tmp_path / "out.ckpt")
    torch.save({"epoch": 1}, tmp_path / "empty.pth")
    with pytest.raises(CheckpointError, match="holds no state dict"):
        convert_checkpoint("icg-official", tmp_path / "empty.pth", tmp_path / "out.ckpt")


def test_shape_mismatch_is_reported(tmp_path: Path) -> None:
    net = mvskit.build_network("icg_mvsnet")
    state = _official_like_state(net)
    state["reg.0.prob.weight"] = torch.zeros(1, 9, 1, 1, 1)
    torch.save({"model": state}, tmp_path / "odd.pth")
    with pytest.raises(CheckpointError, match="do not fit the config"):
        convert_checkpoint("icg-official", tmp_path / "odd.pth", tmp_path / "out.ckpt")


def test_official_checkpoint_cannot_be_loaded_as_mvskit(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="mvskit convert --from"):
        mvskit.load_network(fixture_dir("icg_mvsnet") / "checkpoint.pth")


def test_key_map_collisions_name_both_keys() -> None:
    from mvskit.network.checkpoint import KeyMap

    table = KeyMap(rules=[(r"a\.(x|y)", "b")])
    with pytest.raises(CheckpointError, match=r"official keys 'a.x' and 'module.a.y' both map"):
        table.apply({"a.x": torch.zeros(1), "module.a.y": torch.zeros(1)})
