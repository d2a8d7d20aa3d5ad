"""Checkpoints: the safetensors and torch formats, model cards, ``mvskit info``, and the
short summary of weights that belong to another architecture."""

from __future__ import annotations

import json
import pickle
import re
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

import mvskit
from mvskit.cli import main
from mvskit.kernel.config import dump_config
from mvskit.network.checkpoint import (
    FORMAT,
    CheckpointError,
    convert_checkpoint,
    file_format,
    load_checkpoint,
    load_network,
    load_weights,
    read_checkpoint_file,
    save_checkpoint,
    save_network,
    verify_card,
    weights_sha256,
)
from mvskit.training.checkpoints import RunPaths, training_data
from mvskit.training.run import train
from tests.parity.conftest import fixture_dir
from tests.training.helpers import TINY, RandomScenes

#: A small ICG network (every component of the preset, fewer channels).
SMALL = [
    "model.feature.base_channels=4",
    "model.regularizer.base_channels=4",
    "model.sampler.num_hypotheses=[4,4,4,4]",
]


@pytest.fixture(scope="module")
def net() -> mvskit.CascadeMVSNet:
    torch.manual_seed(0)
    return mvskit.build_network("icg_mvsnet", SMALL)


def _same_weights(a: mvskit.CascadeMVSNet, b: mvskit.CascadeMVSNet) -> None:
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for key in sa:
        assert torch.equal(sa[key], sb[key]), key


def test_both_formats_round_trip_with_the_same_card(tmp_path: Path, net) -> None:
    st = save_network(net, tmp_path / "net.safetensors", meta={"note": "x"})
    pt = save_network(net, tmp_path / "net.ckpt")
    assert file_format(st) == "safetensors" and file_format(pt) == "torch"
    for path in (st, pt):
        loaded = load_network(path)
        _same_weights(net, loaded)
        assert loaded.config == net.config and not loaded.training
    a, b = load_checkpoint(st), load_checkpoint(pt)
    assert a["meta"] == {"note": "x"} and a["format"] == FORMAT
    digest = weights_sha256(net.state_dict())
    assert a["card"]["weights"]["sha256"] == b["card"]["weights"]["sha256"] == digest
    card = a["card"]
    assert card["origin"]["kind"] == "saved"
    assert card["network"]["components"]["aggregator"] == "icg.cva"
    assert card["versions"]["plugins"]["mvskit-icg"] == card["versions"]["plugins"]["mvskit"]
    assert card["weights"]["tensors"] == len(net.state_dict())
    # the format follows the content, not the name
    renamed = tmp_path / "renamed.ckpt"
    renamed.write_bytes(st.read_bytes())
    _same_weights(net, load_network(renamed))


def test_weights_digest_sees_every_change(net) -> None:
    state = {k: v.clone() for k, v in net.state_dict().items()}
    digest = weights_sha256(state)
    key = next(k for k, v in state.items() if v.is_floating_point())
    state[key].view(-1)[0] += 1e-6
    assert weights_sha256(state) != digest
    renamed = {("x" + k if k == key else k): v for k, v in net.state_dict().items()}
    assert weights_sha256(renamed) != digest


def test_loading_safetensors_never_unpickles(
    tmp_path: Path, net, monkeypatch: pytest.MonkeyPatch
) -> None:
    st = save_network(net, tmp_path / "net.safetensors")
    pt = save_network(net, tmp_path / "net.ckpt")

    def refuse(*_args, **_kwargs):
        raise AssertionError("something was unpickled")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "Unpickler", refuse)
    monkeypatch.setattr(torch, "load", refuse)
    _same_weights(net, load_network(st))
    assert verify_card(load_checkpoint(st))
    # the patch is effective: the torch format does go through torch.load
    with pytest.raises(CheckpointError, match="something was unpickled"):
        load_network(pt)


def test_old_checkpoints_load_with_an_inferred_card(tmp_path: Path, net) -> None:
    old = tmp_path / "v1.ckpt"
    torch.save(
        {
            "format": FORMAT,
            "version": 1,
            "config": dump_config(net.config),
            "model": net.state_dict(),
            "meta": {"converted_from": "icg-official", "source_file": "finalmodel_14.ckpt"},
        },
        old,
    )
    _same_weights(net, load_network(old))
    card = load_checkpoint(old)["card"]
    assert card["origin"] == {
        "kind": "converted",
        "format": "icg-official",
        "file": "finalmodel_14.ckpt",
        "inferred": True,
    }
    assert card["weights"]["sha256"] == weights_sha256(net.state_dict())


def test_files_that_are_not_mvskit_checkpoints(tmp_path: Path, net) -> None:
    bare = tmp_path / "bare.safetensors"
    save_file({"w": torch.zeros(2)}, str(bare))
    with pytest.raises(CheckpointError, match="safetensors file with 1 tensors but not an mvskit"):
        load_network(bare)
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(save_network(net, tmp_path / "ok.safetensors").read_bytes()[:5000])
    with pytest.raises(CheckpointError, match="cut.safetensors is not a readable safetensors"):
        load_network(cut)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"hello world, no checkpoint")
    with pytest.raises(CheckpointError, match="garbage.safetensors is not a PyTorch checkpoint"):
        read_checkpoint_file(garbage)


def test_training_state_needs_the_torch_format(tmp_path: Path, net) -> None:
    payload = {
        "config": dump_config(net.config),
        "model": net.state_dict(),
        "optimizer": {"state": {0: {"exp_avg": torch.zeros(2)}}},
    }
    with pytest.raises(CheckpointError, match="'optimizer' cannot be stored in a safetensors"):
        save_checkpoint(tmp_path / "t.safetensors", payload)
    assert not (tmp_path / "t.safetensors").exists()


def test_another_architecture_is_summarised(tmp_path: Path, net) -> None:
    path = save_network(net, tmp_path / "icg.safetensors")
    other = mvskit.build_network("icg_mvsnet", [*SMALL, "model.regularizer.base_channels=8"])
    with pytest.raises(CheckpointError) as info:
        load_weights(other, path)
    message = str(info.value)
    assert "\n" not in message and len(message) < 700, message
    assert "of another shape" in message and "and " in message
    assert "differ in model.regularizer.base_channels" in message
    mvster = mvskit.build_network("mvster")
    with pytest.raises(CheckpointError) as info:
        load_weights(mvster, path)
    message = str(info.value)
    assert len(message) < 900 and "\n" not in message, message
    assert "unexpected (" in message
    assert "model.aggregator (icg.cva in the file, mvskit.group_correlation in the network)" in (
        message
    )


def test_a_file_whose_weights_do_not_fit_its_config(tmp_path: Path, net) -> None:
    """Without a second config to compare with, the summary names the components whose
    weights differ."""
    state = dict(net.state_dict())
    del state["regularizers.3.net.prob.weight"]
    bad = tmp_path / "bad.ckpt"
    torch.save(
        {"format": FORMAT, "version": 1, "config": dump_config(net.config), "model": state},
        bad,
    )
    with pytest.raises(CheckpointError) as info:
        load_network(bad)
    message = str(info.value)
    assert "1 missing (regularizers.3.net.prob.weight)" in message
    assert "model.regularizer (mvskit.reg2d)" in message


def test_info_prints_the_card_and_checks_the_digest(tmp_path: Path, net, capsys) -> None:
    path = save_network(net, tmp_path / "net.safetensors")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^origin +saved$", out, re.M) and "icg.cva" in out and "mvskit-icg" in out
    assert "(the weights match this digest)" in out
    assert main(["info", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["weights"]["sha256"] == weights_sha256(
        net.state_dict()
    )
    # the weights change after the card was written: info says so (a checkpoint error)
    data = load_checkpoint(path)
    tampered = {k: v.clone() for k, v in data["model"].items()}
    next(v for v in tampered.values() if v.is_floating_point()).view(-1)[0] += 1.0
    header = {k: json.dumps(v) for k, v in data.items() if k != "model"}
    save_file(tampered, str(tmp_path / "tampered.safetensors"), metadata=header)
    assert main(["info", str(tmp_path / "tampered.safetensors")]) != 0
    assert "the weights do not have the SHA-256 of the card" in capsys.readouterr().err


def test_converted_checkpoint_card_says_where_it_came_from(tmp_path: Path, capsys) -> None:
    src = fixture_dir("icg_mvsnet") / "checkpoint.pth"
    out, _ = convert_checkpoint(
        "icg-official", src, tmp_path / "icg.safetensors", trained_on="the fixture's weights"
    )
    assert file_format(out) == "safetensors"
    card = load_checkpoint(out)["card"]
    origin = card["origin"]
    assert origin["kind"] == "converted" and origin["format"] == "icg-official"
    assert origin["repository"] == "https://github.com/YuhsiHu/ICG-MVSNet"
    assert origin["file"] == "checkpoint.pth" and origin["preset"] == "icg_mvsnet"
    assert origin["trained_on"] == "the fixture's weights"
    assert origin["converter"].startswith("mvskit-icg ")
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"^origin +converted$", text, re.M) and "YuhsiHu/ICG-MVSNet" in text


def test_training_checkpoints_carry_a_card(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    result = train(
        "icg_mvsnet",
        RandomScenes(8),
        out,
        val_set=RandomScenes(2),
        overrides=[*TINY, *SMALL, "train.epochs=1"],
        progress=False,
        log=lambda _m: None,
    )
    paths = RunPaths(out)
    final = load_checkpoint(paths.final)
    card = final["card"]
    assert card["origin"]["kind"] == "trained" and card["training"]["step"] == result.step
    assert card["validation"] == pytest.approx(result.validation) and card["validation"]
    assert card["training"]["validated_after_epoch"] == 1
    assert card["command"]  # this process's command line
    assert verify_card(final)
    # the final weights also go to RUN/model.safetensors, with the same card and weights
    weights = load_checkpoint(paths.weights)
    assert file_format(paths.weights) == "safetensors" and "optimizer" not in weights
    assert weights["card"]["weights"] == card["weights"]
    assert weights["card"]["validation"] == card["validation"]
    _same_weights(load_network(paths.final), load_network(paths.weights))
    for path in (paths.final, paths.weights, paths.step_checkpoints()[0][1]):
        assert main(["info", str(path)]) == 0
        text = capsys.readouterr().out
        assert re.search(r"^origin +trained$", text, re.M), text
        validated = re.search(r"^validation +ade ", text, re.M)
        assert bool(validated) == (path != paths.step_checkpoints()[0][1]), text


def test_training_data_of_the_card(tmp_path: Path) -> None:
    payload = {
        "config": {"data": {"kind": "mvsnet", "train": {"scans": "lists/train.txt"}}},
        "meta": {"data": {"train": "MVSNetDataset(3 scans, 15 samples)"}},
    }
    argv = ["/venv/bin/mvskit", "train", "icg_mvsnet", "--data", str(tmp_path), "--kind=mvsnet"]
    data = training_data(payload, argv)
    assert data == {
        "train": "MVSNetDataset(3 scans, 15 samples)",
        "config": {"kind": "mvsnet", "train": {"scans": "lists/train.txt"}},
        "train_folder": str(tmp_path.resolve()),
        "kind": "mvsnet",
    }
    # another program's command line names no folders
    assert "train_folder" not in training_data(payload, ["script.py", "--data", "x"])
