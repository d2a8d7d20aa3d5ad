"""The paper's ablation tables as built-in comparison specs (``icg_table2``, ``icg_table3``)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import mvskit
from mvskit.compare import ComparisonData, ComparisonSpec
from mvskit.kernel.config import dump_config, load_config
from mvskit.network import CascadeMVSNet
from mvskit.synth import generate
from mvskit.training.run import train

TABLE3 = {
    "c0_f0": (0, 0),
    "c0_f1": (0, 1),
    "c1_f0": (1, 0),
    "c1_f1": (1, 1),
    "c2_f2": (2, 2),
    "c3_f3": (3, 3),
    "c4_f4": (4, 4),
}
TINY = [
    "train.max_steps=2",
    "train.batch_size=1",
    "train.schedule.warmup_iters=1",
    "train.log_every=1",
]


def builtin(name: str) -> ComparisonSpec:
    return ComparisonSpec.load(Path(str(mvskit.get_registry().comparison(name))))


def _get(tree: dict, key: str):
    for part in key.split("."):
        tree = (tree or {}).get(part)
    return tree


def test_the_plugin_registers_its_comparisons_and_the_demo() -> None:
    reg = mvskit.get_registry()
    ours = {n for n, (_, p) in reg.comparisons().items() if p.distribution == "mvskit-icg"}
    assert ours == {"icg_modules", "icg_table2", "icg_table3"}
    assert reg.demo() == "icg_table2"
    for name in ours:
        assert builtin(name).name == name


def test_table3_resolves_its_seven_rows_with_the_declared_channels() -> None:
    spec = builtin("icg_table3")
    assert dict.fromkeys(spec.variants) == dict.fromkeys(TABLE3)  # the paper's order
    assert spec.seeds == [0, 1, 2]
    for variant, (n_c, n_f) in TABLE3.items():
        config = spec.variant_config(variant, 0)
        agg = [config.model.aggregator.config(s) for s in range(config.model.num_stages)]
        assert {(a.coarse_channels, a.fine_channels) for a in agg} == {(n_c, n_f)}, variant
        net = CascadeMVSNet(config)
        groups = [8, 8, 4, 4]
        expected = [8] + [g + n_c + n_f for g in groups[1:]]
        assert [a.out_channels for a in net.aggregators] == expected, variant
        assert [r.net.conv0.conv.weight.shape[1] for r in net.regularizers] == expected
        # every row changes the channel counts only (and the sharing where they differ)
        allowed = {
            "model.aggregator.coarse_channels",
            "model.aggregator.fine_channels",
            "model.aggregator.share_branches",
        }
        assert set(spec.differences(variant)) <= allowed, variant
    official = spec.variant_config("c1_f1", 0)
    assert dump_config(official)["model"] == dump_config(load_config("icg_mvsnet"))["model"]


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> ComparisonData:
    root = tmp_path_factory.mktemp("ablation") / "data"
    generate(root, scenes=2, views=3, size=(64, 64), seed=1, lights=1, progress=False)
    return ComparisonData.from_synthetic(root)


@pytest.mark.parametrize("variant", list(TABLE3))
def test_table3_rows_train(variant: str, tiny_data: ComparisonData, tmp_path: Path) -> None:
    spec = builtin("icg_table3").updated(set=[*builtin("icg_table3").set, *TINY])
    config = spec.variant_config(variant, 0)
    result = train(
        config,
        tiny_data.train,
        tmp_path / "run",
        device="cpu",
        progress=False,
        log=lambda m: None,
    )
    assert result.step == 2 and len(result.history) == 2
    assert all(math.isfinite(float(r.loss)) for r in result.history)
    net = mvskit.load_network(result.checkpoint)
    n_c, n_f = TABLE3[variant]
    assert net.aggregators[1].out_channels == 8 + n_c + n_f


TABLE2 = {
    "baseline": set(),
    "with_ivf": {"feature"},
    "with_cva": {"aggregator"},
    "icg_mvsnet": {"feature", "aggregator"},
}


def test_table2_variants_differ_from_the_base_in_their_modules_only() -> None:
    spec = builtin("icg_table2")
    assert list(spec.variants) == list(TABLE2)
    assert spec.seeds == [0, 1, 2] and spec.base == "icg_baseline"
    assert all(o.startswith("train.") for o in spec.set)  # an explicit training recipe
    base = dump_config(spec.variant_config("baseline", 0))
    assert base["model"]["feature"]["type"] == "mvskit.fpn"
    assert base["model"]["aggregator"]["type"] == "mvskit.group_correlation"
    names = {"feature": "icg.ivf_fpn", "aggregator": "icg.cva"}
    for variant, modules in TABLE2.items():
        assert len(spec.variants[variant]) == len(modules), variant  # one line per module
        mine = dump_config(spec.variant_config(variant, 0))
        changed = {key.split(".")[1] for key in spec.differences(variant)}
        assert changed == modules, variant
        assert all(key.startswith("model.") for key in spec.differences(variant))
        for module in modules:
            assert mine["model"][module]["type"] == names[module]
        # settings both components have keep the base's values
        for key in spec.differences(variant):
            a, b = _get(base, key), _get(mine, key)
            assert key.endswith(".type") or a is None or b is None, (variant, key, a, b)


def test_table2_full_variant_is_icg_mvsnet_and_baseline_is_mvster_without_mono() -> None:
    spec = builtin("icg_table2")
    full = dump_config(spec.variant_config("icg_mvsnet", 0))
    preset = dump_config(load_config("icg_mvsnet", [*spec.set, "train.seed=0"]))
    for section in ("model", "loss", "train"):
        assert full[section] == preset[section], section
    net = CascadeMVSNet(spec.variant_config("icg_mvsnet", 0))
    assert sum(p.numel() for p in net.parameters()) == 1471054
    # the baseline's modules are MVSTER's (preset mvster of mvskit-baselines); only the
    # regularizer keeps ICG-MVSNet's widths, so that the variants differ in one module each
    base = dump_config(spec.variant_config("baseline", 0))["model"]
    mvster = dump_config(load_config("mvster"))["model"]
    for slot in ("feature", "sampler", "aggregator"):
        assert base[slot] == mvster[slot], slot
    assert base["head"] == mvster["head"]
    assert base["regularizer"] == preset["model"]["regularizer"]
