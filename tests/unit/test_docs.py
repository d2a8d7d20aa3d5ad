"""The documentation covers what is installed, and its plugin example works."""

from __future__ import annotations

import re
import sys
import textwrap
from pathlib import Path

import pytest
import torch

import mvskit
from mvskit.cli import build_parser
from mvskit.kernel.registry import Registry, get_registry
from mvskit.testing.conformance import tiny_batch

DOCS = Path(__file__).resolve().parents[2] / "docs"


def _all_docs() -> str:
    return "\n".join(p.read_text(encoding="utf-8") for p in sorted(DOCS.glob("**/*.md")))


def test_every_registered_component_is_documented() -> None:
    text = _all_docs()
    missing = [e.name for e in get_registry().components() if f"`{e.name}`" not in text]
    assert not missing, f"components without documentation in docs/: {missing}"


def test_every_command_is_documented() -> None:
    text = _all_docs()
    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    missing = [name for name in commands if f"mvskit {name}" not in text]
    assert not missing, f"commands without documentation in docs/: {missing}"


def test_index_links_every_page() -> None:
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    pages = {p.name for p in DOCS.glob("*.md")} - {"index.md"}
    linked = set(re.findall(r"\(([a-z0-9_]+\.md)\)", index))
    assert pages <= linked, f"pages not linked from docs/index.md: {sorted(pages - linked)}"
    for name in linked:
        assert (DOCS / name).is_file(), f"docs/index.md links a missing page {name}"


def _code_blocks(page: str, lang: str) -> list[str]:
    text = (DOCS / page).read_text(encoding="utf-8")
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def test_plugin_example_registers_and_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The plugin of docs/plugins.md, written out file by file, registers and assembles."""
    blocks = {
        b.splitlines()[0].strip("# ").strip(): b
        for b in _code_blocks("plugins.md", "python")
        if b.startswith("# myplugin/")
    }
    assert {"myplugin/attention.py", "myplugin/plugin.py"} <= set(blocks)
    pkg = tmp_path / "myplugin"
    (pkg / "presets").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    for name, code in blocks.items():
        (tmp_path / name).write_text(textwrap.dedent(code))
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    plugin = importlib.import_module("myplugin.plugin")
    reg = Registry.from_entry_points(strict=True, disable="")
    reg.add_plugin(plugin, "myplugin", distribution="mvskit-myplugin")
    entry = reg.get("cost_aggregator", "myplugin.sharp")
    assert entry.plugin.distribution == "mvskit-myplugin"
    net = mvskit.build_network(
        {
            "base": "icg_mvsnet",
            "model": {"aggregator": {"type": "myplugin.sharp", "groups": [8, 8, 4, 4]}},
        },
        registry=reg,
    ).eval()
    with torch.inference_mode():
        out = net(tiny_batch(batch_size=1))
    assert torch.isfinite(out.depth).all()
    for mod in [m for m in sys.modules if m.startswith("myplugin")]:
        del sys.modules[mod]
