"""Huge-page allocations: the variable torch reads, and that the command line sets it
before torch is imported (``import mvskit`` itself imports no torch)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mvskit.utils import hugepages


def test_enable_sets_the_variable_only_where_it_is_unset() -> None:
    env: dict[str, str] = {}
    assert hugepages.enable(env) and env == {hugepages.VARIABLE: "1"}
    kept = {hugepages.VARIABLE: "0"}
    assert not hugepages.enable(kept) and kept == {hugepages.VARIABLE: "0"}


def test_environment_is_what_enabled_reads() -> None:
    assert hugepages.enabled(hugepages.environment(True))
    assert not hugepages.enabled(hugepages.environment(False))


@pytest.mark.parametrize(("value", "on"), [("1", True), ("0", False), ("", False), ("yes", False)])
def test_enabled_reads_the_variable_as_torch_does(value: str, on: bool) -> None:
    assert hugepages.enabled({hugepages.VARIABLE: value}) is on
    assert not hugepages.enabled({})


@pytest.mark.parametrize(
    ("text", "mode"),
    [
        ("always [madvise] never\n", "madvise"),
        ("[always] madvise never\n", "always"),
        ("always madvise [never]\n", "never"),
        ("garbled\n", None),
    ],
)
def test_kernel_mode_is_the_bracketed_word(text: str, mode: str | None, tmp_path: Path) -> None:
    setting = tmp_path / "enabled"
    setting.write_text(text)
    assert hugepages.kernel_mode(setting) == mode
    assert hugepages.kernel_mode(tmp_path / "missing") is None


_PROBE = """
import os, sys

class Probe:
    def find_spec(self, name, path=None, target=None):
        if name == "torch":
            print("at torch import:", os.environ.get("THP_MEM_ALLOC_ENABLE"))
            sys.meta_path.remove(self)
        return None

sys.meta_path.insert(0, Probe())
import mvskit
print("torch after import mvskit:", "torch" in sys.modules)
from mvskit import __version__, build_network
print("torch after build_network:", "torch" in sys.modules)
"""


def _probe(code: str, **env: str) -> str:
    base = {k: v for k, v in __import__("os").environ.items() if k != hugepages.VARIABLE}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**base, **env}
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_import_mvskit_is_light_and_its_names_load_on_use() -> None:
    out = _probe(_PROBE)
    assert "torch after import mvskit: False" in out
    assert "torch after build_network: True" in out


def test_the_command_line_turns_huge_pages_on_before_torch_starts() -> None:
    code = _PROBE.replace("import mvskit\n", "import mvskit.cli\n", 1)
    assert "at torch import: 1" in _probe(code)
    assert "at torch import: 0" in _probe(code, THP_MEM_ALLOC_ENABLE="0")
