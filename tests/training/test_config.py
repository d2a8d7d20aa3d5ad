"""The ``train:`` and ``data:`` config sections, and the official recipe in the ICG preset."""

from __future__ import annotations

import pytest

from mvskit.kernel.config import ConfigError, config_from_dict, dump_config, load_config
from mvskit.kernel.config.jobs import DataConfig, TrainConfig
from mvskit.kernel.registry import Registry, hookimpl


def test_icg_preset_holds_the_official_recipe() -> None:
    cfg = load_config("icg_mvsnet")
    assert cfg.loss is not None and cfg.loss.name == "icg.cross_entropy"
    t = cfg.train
    assert t is not None
    assert (t.batch_size, t.epochs, t.seed) == (4, 15, 0)
    assert t.optimizer.type == "adam" and t.optimizer.lr == 0.002
    assert t.optimizer.betas == (0.9, 0.999) and t.optimizer.weight_decay == 0.0
    s = t.schedule
    assert s.type == "warmup_multistep"
    assert s.milestones == [1, 3, 5, 7, 9, 11, 13]
    assert s.gamma == 1 / 1.5 and s.warmup_factor == 1 / 3 and s.warmup_iters == 500
    assert config_from_dict(dump_config(cfg)) == cfg


def test_overrides_reach_the_train_section() -> None:
    cfg = load_config("icg_mvsnet", ["train.optimizer.type=sgd", "train.optimizer.lr=0.1"])
    assert cfg.train.optimizer.type == "sgd" and cfg.train.optimizer.momentum == 0.9


def test_unknown_train_setting_is_named() -> None:
    with pytest.raises(ConfigError, match="train.batchsize"):
        load_config("icg_mvsnet", ["train.batchsize=3"])


def test_global_batch_over_processes() -> None:
    t = TrainConfig(batch_size=8, micro_batch_size=2)
    assert t.per_process_batch(2) == 4
    assert t.micro_batches(2) == (2, 2)
    assert t.micro_batches(1) == (2, 4)
    with pytest.raises(ValueError, match="batch_size 8 .* not divisible by the 3 processes"):
        t.per_process_batch(3)
    with pytest.raises(ValueError, match="micro_batch_size 3 does not divide"):
        TrainConfig(batch_size=4, micro_batch_size=3).micro_batches(1)


def test_lr_scaling() -> None:
    base = {"batch_size": 16, "reference_batch_size": 4, "optimizer": {"lr": 0.001}}
    assert TrainConfig(**base).scaled_lr() == 0.001
    assert TrainConfig(**base, lr_scaling="linear").scaled_lr() == pytest.approx(0.004)
    assert TrainConfig(**base, lr_scaling="sqrt").scaled_lr() == pytest.approx(0.002)
    with pytest.raises(ValueError, match="lr_scaling 'linear' needs train.reference_batch_size"):
        TrainConfig(batch_size=16, lr_scaling="linear")


def test_data_section_checks_option_names() -> None:
    d = DataConfig(kind="mvsnet", options={"num_views": 3}, train={"random_sources": True})
    assert d.split_options("train") == {"num_views": 3, "random_sources": True}
    assert d.split_options("val") == {"num_views": 3}
    with pytest.raises(ValueError, match="unknown option.*num_view"):
        DataConfig(kind="mvsnet", options={"num_view": 3})
    with pytest.raises(ValueError, match="unknown dataset kind 'mvsnett'"):
        DataConfig(kind="mvsnett")


def test_data_section_knows_the_datasets_of_the_registry_it_is_validated_with() -> None:
    class MyLayout:
        kind = "my_layout"

        def __init__(self, root, *, frames: int = 3) -> None:
            self.root, self.frames = root, frames

    class Plugin:
        @hookimpl
        def mvskit_register(self, register):
            register.dataset(MyLayout)

    reg = Registry.from_entry_points(strict=True, disable="")
    reg.add_plugin(Plugin(), "layouts")
    data = {"kind": "my_layout", "options": {"frames": 5}}
    checked = DataConfig.model_validate(data, context={"registry": reg})
    assert checked.split_options("train") == {"frames": 5}
    with pytest.raises(ValueError, match="unknown option.*framez"):
        DataConfig.model_validate({**data, "options": {"framez": 5}}, context={"registry": reg})
    with pytest.raises(ValueError, match="unknown dataset kind 'my_layout'"):
        DataConfig.model_validate(data)  # the installed plugins have no such layout
