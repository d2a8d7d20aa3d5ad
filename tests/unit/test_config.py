"""Configs: presets, base chains, overrides, per-stage values, round trips, errors."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from mvskit.kernel.config import (
    ConfigError,
    apply_overrides,
    config_to_yaml,
    dump_config,
    load_config,
    merge,
)
from mvskit.kernel.registry import Registry
from mvskit.network import CascadeMVSNet


def _write(path: Path, data: dict | str) -> Path:
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def test_every_preset_round_trips(registry: Registry) -> None:
    presets = registry.presets()
    assert "icg_mvsnet" in presets
    for name in presets:
        cfg = load_config(name)
        again = load_config(yaml.safe_load(config_to_yaml(cfg)))
        assert again == cfg, name
        assert dump_config(again) == dump_config(cfg)


def test_per_stage_lists_and_scalars() -> None:
    cfg = load_config("icg_mvsnet")
    agg = cfg.model.aggregator
    assert [c.groups for c in agg.stages] == [8, 8, 4, 4]
    assert [c.temperature for c in agg.stages] == [2.0] * 4
    out = agg.to_dict()
    assert out["groups"] == [8, 8, 4, 4] and out["temperature"] == 2.0


def test_wrong_number_of_stage_values() -> None:
    with pytest.raises(
        ConfigError, match=r"model.aggregator.groups: 3 per-stage values .* 4 stages"
    ):
        load_config("icg_mvsnet", ["model.aggregator.groups=[8,8,4]"])


def test_unknown_setting_is_named_with_hint() -> None:
    with pytest.raises(
        ConfigError,
        match=r"model.aggregator: unknown setting 'tempreature' "
        r"\(did you mean 'temperature'\?\)",
    ):
        load_config("icg_mvsnet", ["model.aggregator.tempreature=1"])


def test_unknown_component_lists_matches_and_plugins() -> None:
    with pytest.raises(ConfigError) as err:
        load_config("icg_mvsnet", ["model.aggregator.type=icg.cvx"])
    text = str(err.value)
    assert "model.aggregator.type" in text and "Did you mean: icg.cva" in text
    assert "Loaded plugins:" in text


def test_invalid_value_names_stage_and_field() -> None:
    with pytest.raises(ConfigError, match=r"model.sampler \(stage 2\).*num_hypotheses"):
        load_config("icg_mvsnet", ["model.sampler.num_hypotheses=[8,1,4,4]"])


def test_unknown_top_level_key() -> None:
    with pytest.raises(ConfigError, match="modle"):
        load_config({"base": "icg_mvsnet", "modle": {}})


def test_base_chain_and_type_change_replaces_subtree(tmp_path: Path) -> None:
    mid = _write(
        tmp_path / "mid.yaml", {"base": "icg_mvsnet", "model": {"aggregator": {"temperature": 1.0}}}
    )
    leaf = _write(
        tmp_path / "leaf.yaml",
        {
            "base": "mid.yaml",
            "model": {"aggregator": {"type": "mvskit.group_correlation", "groups": [8, 8, 4, 4]}},
        },
    )
    cfg = load_config(str(mid))
    assert cfg.model.aggregator.config(1).temperature == 1.0
    cfg = load_config(str(leaf))
    # share_branches (a CVA setting) and the temperature did not leak into the new type
    assert cfg.model.aggregator.name == "mvskit.group_correlation"
    assert cfg.model.aggregator.config(0).temperature == 2.0
    assert cfg.model.feature.name == "icg.ivf_fpn"


def test_override_type_drops_old_settings() -> None:
    cfg = load_config(
        "icg_mvsnet",
        ["model.aggregator.type=mvskit.group_correlation", "model.aggregator.groups=[8,8,4,4]"],
    )
    assert cfg.model.aggregator.name == "mvskit.group_correlation"


def test_overrides_parse_yaml_values() -> None:
    data = apply_overrides({"a": {"b": 1}}, ["a.c=[1, 2]", "a.b=false", "x.y=hello"])
    assert data == {"a": {"b": False, "c": [1, 2]}, "x": {"y": "hello"}}
    with pytest.raises(ConfigError, match="expected dotted.key=value"):
        apply_overrides({}, ["novalue"])
    with pytest.raises(ConfigError, match="a.b is a int"):
        apply_overrides({"a": {"b": 1}}, ["a.b.c=2"])


def test_merge_rule() -> None:
    base = {"m": {"type": "x", "k": 1, "j": 2}, "l": [1, 2]}
    assert merge(base, {"m": {"k": 3}}) == {"m": {"type": "x", "k": 3, "j": 2}, "l": [1, 2]}
    assert merge(base, {"m": {"type": "y"}}) == {"m": {"type": "y"}, "l": [1, 2]}
    assert merge(base, {"l": [3]})["l"] == [3]


def test_yaml_errors_name_the_file(tmp_path: Path) -> None:
    bad = _write(tmp_path / "bad.yaml", "model: [unclosed\n")
    with pytest.raises(ConfigError, match="bad.yaml: not valid YAML"):
        load_config(str(bad))
    lst = _write(tmp_path / "list.yaml", "- 1\n- 2\n")
    with pytest.raises(ConfigError, match="list.yaml: a config must be a mapping"):
        load_config(str(lst))
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(str(tmp_path / "missing.yaml"))
    with pytest.raises(ConfigError, match="neither a config file nor a preset"):
        load_config("no_such_preset")


def test_base_cycle(tmp_path: Path) -> None:
    _write(tmp_path / "a.yaml", {"base": "b.yaml"})
    _write(tmp_path / "b.yaml", {"base": "a.yaml"})
    with pytest.raises(ConfigError, match="cycle"):
        load_config(str(tmp_path / "a.yaml"))


def test_yaml_is_data_only(tmp_path: Path) -> None:
    evil = _write(tmp_path / "evil.yaml", "model: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(str(evil))


def test_network_carries_resolved_config() -> None:
    net = CascadeMVSNet.from_config("icg_mvsnet", ["model.aggregator.temperature=1.5"])
    assert net.config.model.aggregator.config(3).temperature == 1.5
    assert load_config(dump_config(net.config)) == net.config


def test_override_with_a_mapping_of_another_type_replaces_the_subtree() -> None:
    assert apply_overrides({"a": {"type": "x", "k": 1}}, ["a={type: y}"]) == {"a": {"type": "y"}}
    assert apply_overrides({"a": {"type": "x", "k": 1}}, ["a={j: 2}"]) == {
        "a": {"type": "x", "k": 1, "j": 2}
    }
    cfg = load_config(
        "icg_mvsnet",
        ["model.aggregator={type: mvskit.group_correlation, groups: [8, 8, 4, 4]}"],
    )
    assert cfg.model.aggregator.name == "mvskit.group_correlation"


def test_config_objects_take_overrides() -> None:
    cfg = load_config("icg_mvsnet")
    for source in (cfg, cfg.model):
        again = load_config(source, ["model.aggregator.temperature=1.5"])
        assert again.model.aggregator.config(0).temperature == 1.5
        assert again.model.feature == cfg.model.feature
    net = CascadeMVSNet.from_config(cfg, ["model.head=soft_argmax"])
    assert net.config.model.head == "soft_argmax" and net.config.loss == cfg.loss


def test_missing_base_path_does_not_fall_back_to_a_preset(tmp_path: Path) -> None:
    leaf = _write(tmp_path / "leaf.yaml", {"base": "configs/icg_mvsnet.yaml"})
    with pytest.raises(ConfigError, match=r"'configs/icg_mvsnet.yaml' does not exist"):
        load_config(str(leaf))
    bare = _write(tmp_path / "bare.yaml", {"base": "icg_mvsnet.yaml"})  # a preset's file name
    assert load_config(str(bare)).model.feature.name == "icg.ivf_fpn"


def test_validated_choices_must_fit_their_slot() -> None:
    from mvskit.kernel.config import ModelConfig

    model = load_config("icg_mvsnet").model
    slots = {k: getattr(model, k) for k in ("feature", "sampler", "aggregator", "regularizer")}
    assert ModelConfig(num_stages=4, **slots) == model
    with pytest.raises(ConfigError, match="configured for 4 stages, the network has 3"):
        ModelConfig(num_stages=3, **slots)
    with pytest.raises(ConfigError, match="expected a depth_sampler, got the cost_aggregator"):
        ModelConfig(num_stages=4, **{**slots, "sampler": model.aggregator})
