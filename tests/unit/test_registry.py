"""Plugin loading: isolation of broken plugins, strict mode, disabling, duplicates, lookups."""

from __future__ import annotations

import sys
import types
from importlib import metadata
from typing import Literal

import pytest

from mvskit.components import CorrelationSettings, GroupCorrelation
from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.registry import (
    DuplicateComponentError,
    InvalidComponentError,
    PluginLoadError,
    Registry,
    UnknownComponentError,
    hookimpl,
)


class _FakeDist:
    def __init__(self, name: str, version: str = "9.9") -> None:
        self.metadata = {"Name": name}
        self.version = version


def _entry_point(name: str, value: str, dist: str) -> metadata.EntryPoint:
    ep = metadata.EntryPoint(name=name, value=value, group="mvskit")
    return ep._for(_FakeDist(dist))  # type: ignore[attr-defined]


def _module(name: str, source: str) -> types.ModuleType:
    mod = types.ModuleType(name)
    sys.modules[name] = mod
    exec(compile(source, name, "exec", dont_inherit=True), mod.__dict__)
    return mod


class Better(GroupCorrelation):
    """A third-party aggregator."""

    class Config(CorrelationSettings):
        type: Literal["thirdparty.better"] = "thirdparty.better"


@pytest.fixture
def fake_entry_points(monkeypatch: pytest.MonkeyPatch):
    """Adds entry points to the real ones for the duration of a test."""
    extra: list[metadata.EntryPoint] = []
    real = metadata.entry_points

    def entry_points(**kw):
        found = list(real(**kw))
        if kw.get("group") == "mvskit":
            found += extra
        return found

    monkeypatch.setattr(metadata, "entry_points", entry_points)
    yield extra
    for ep in extra:
        sys.modules.pop(ep.value.split(":")[0], None)


def test_installed_plugins_load(registry: Registry) -> None:
    names = {p.name for p in registry.loaded_plugins}
    assert {"core", "icg", "baselines"} <= names
    dists = {e.name: e.plugin.distribution for e in registry.components()}
    assert dists["icg.cva"] == "mvskit-icg"
    assert dists["mvskit.reg2d"] == "mvskit"


def test_broken_plugin_is_reported_and_others_load(fake_entry_points) -> None:
    fake_entry_points.append(_entry_point("broken", "mvskit_test_missing_module", "broken-dist"))
    with pytest.warns(RuntimeWarning, match="broken-dist 9.9"):
        reg = Registry.from_entry_points(strict=False, disable="")
    failed = {p.name: p for p in reg.failed_plugins}
    assert "broken" in failed
    info = failed["broken"]
    assert info.distribution == "broken-dist" and info.version == "9.9"
    assert "ModuleNotFoundError" in (info.error or "")
    assert "mvskit_test_missing_module" in info.value
    assert reg.get("cost_aggregator", "icg.cva")  # the rest still loaded


def test_plugin_failing_in_its_hook_is_rolled_back(fake_entry_points) -> None:
    _module(
        "mvskit_test_halfway",
        f"""
from mvskit.kernel.registry import hookimpl
from {__name__} import Better

@hookimpl
def mvskit_register(register):
    register.component(Better)
    raise RuntimeError("boom after registering")
""",
    )
    fake_entry_points.append(_entry_point("halfway", "mvskit_test_halfway", "halfway-dist"))
    with pytest.warns(RuntimeWarning, match="boom after registering"):
        reg = Registry.from_entry_points(strict=False, disable="")
    assert "thirdparty.better" not in {e.name for e in reg.components()}


def test_strict_mode_raises(fake_entry_points, monkeypatch: pytest.MonkeyPatch) -> None:
    fake_entry_points.append(_entry_point("broken", "mvskit_test_missing_module", "broken-dist"))
    monkeypatch.setenv("MVSKIT_PLUGINS_STRICT", "1")
    with pytest.raises(PluginLoadError, match="broken-dist"):
        Registry.from_entry_points(disable="")


def test_disable_external_plugins(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MVSKIT_DISABLE_PLUGINS", "1")
    reg = Registry.from_entry_points(strict=True)
    assert {p.name for p in reg.loaded_plugins} == {"core"}
    assert {p.name for p in reg.disabled} >= {"icg", "baselines"}
    with pytest.raises(UnknownComponentError, match="Disabled plugins: .*icg"):
        reg.get("cost_aggregator", "icg.cva")


def test_disable_selected_plugin() -> None:
    reg = Registry.from_entry_points(strict=True, disable="icg")
    names = {p.name for p in reg.loaded_plugins}
    assert "icg" not in names and "baselines" in names


def test_duplicate_names_refuse_the_second_plugin(fake_entry_points) -> None:
    _module(
        "mvskit_test_dup",
        """
from typing import Literal
from mvskit.components import GroupCorrelation
from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.registry import hookimpl

class Copy(GroupCorrelation):
    class Config(ComponentConfig):
        type: Literal["icg.cva"] = "icg.cva"

@hookimpl
def mvskit_register(register):
    register.component(Copy)
""",
    )
    fake_entry_points.append(_entry_point("dup", "mvskit_test_dup", "copycat-dist"))
    with pytest.raises(DuplicateComponentError) as err:
        Registry.from_entry_points(strict=True, disable="")
    assert "mvskit-icg" in str(err.value) and "copycat-dist" in str(err.value)
    # outside strict mode the second registration refuses that plugin alone: plugins load
    # core first, then by entry-point name, so "dup" holds the name and "icg" is refused
    with pytest.warns(RuntimeWarning, match="'icg'.*registered twice"):
        reg = Registry.from_entry_points(strict=False, disable="")
    (failed,) = reg.failed_plugins
    assert failed.name == "icg" and "mvskit-icg" in failed.error and "copycat-dist" in failed.error
    assert reg.get("cost_aggregator", "icg.cva").plugin.distribution == "copycat-dist"
    assert {"core", "dup", "baselines"} <= {p.name for p in reg.loaded_plugins}
    assert "icg.ivf_fpn" not in {e.name for e in reg.components()}  # refused whole


def test_unknown_name_suggests_and_lists_plugins(registry: Registry) -> None:
    with pytest.raises(UnknownComponentError) as err:
        registry.get("cost_aggregator", "icg.cvaa")
    text = str(err.value)
    assert "Did you mean: icg.cva" in text
    assert "Loaded plugins:" in text and "mvskit-icg" in text


def test_wrong_kind_is_named(registry: Registry) -> None:
    with pytest.raises(UnknownComponentError, match="is a cost_aggregator, not a regularizer"):
        registry.get("regularizer", "icg.cva")


def test_in_process_plugin_and_invalid_components() -> None:
    reg = Registry(strict=True)

    class Plugin:
        @hookimpl
        def mvskit_register(self, register):
            register.component(Better)

    reg.add_plugin(Plugin(), "local")
    assert reg.get("cost_aggregator", "thirdparty.better").plugin.name == "local"

    class NotAComponent:
        pass

    class Bad:
        @hookimpl
        def mvskit_register(self, register):
            register.component(NotAComponent)

    with pytest.raises(PluginLoadError, match="does not implement one of the mvskit interfaces"):
        reg.add_plugin(Bad(), "bad")


def test_component_names_must_be_namespaced() -> None:
    class Flat(GroupCorrelation):
        class Config(ComponentConfig):
            type: Literal["flatname"] = "flatname"

    from mvskit.kernel.registry import PluginInfo, Register

    register = Register(Registry(strict=False), PluginInfo("x", "x", "x", "0"))
    with pytest.raises(InvalidComponentError, match="namespaced"):
        register.component(Flat)


def test_misspelled_hook_is_a_load_failure() -> None:
    reg = Registry(strict=False)

    class Typo:
        @hookimpl
        def mvskit_regster(self, register):  # misspelled
            pass

    with pytest.warns(RuntimeWarning, match="mvskit_regster"):
        reg.add_plugin(Typo(), "typo")
    assert reg.failed_plugins and reg.failed_plugins[0].name == "typo"


def test_duplicate_preset_names_hard_error(tmp_path) -> None:
    (tmp_path / "icg_mvsnet.yaml").write_text("model: {}\n")
    reg = Registry.from_entry_points(strict=True, disable="")

    class Shadowing:
        @hookimpl
        def mvskit_register(self, register):
            register.presets(tmp_path)

    with pytest.raises(DuplicateComponentError, match="preset 'icg_mvsnet'") as err:
        reg.add_plugin(Shadowing(), "shadow", distribution="copycat-dist")
    assert "mvskit-icg" in str(err.value) and "copycat-dist" in str(err.value)
    assert reg.presets()["icg_mvsnet"][1].distribution == "mvskit-icg"


def test_duplicate_rolls_back_the_plugins_other_registrations() -> None:
    reg = Registry.from_entry_points(strict=True, disable="")

    class Copy(GroupCorrelation):
        class Config(ComponentConfig):
            type: Literal["icg.cva"] = "icg.cva"

    class HalfDuplicate:
        @hookimpl
        def mvskit_register(self, register):
            register.component(Better)
            register.component(Copy)

    with pytest.raises(DuplicateComponentError):
        reg.add_plugin(HalfDuplicate(), "half")
    assert "thirdparty.better" not in {e.name for e in reg.components()}
    assert "half" not in {p.name for p in reg.plugins} and reg.pm.get_plugin("half") is None


def test_disabling_an_unknown_plugin_warns() -> None:
    with pytest.warns(RuntimeWarning, match="names no installed plugin: icgg"):
        reg = Registry.from_entry_points(strict=True, disable="icgg")
    assert "icg" in {p.name for p in reg.loaded_plugins}
