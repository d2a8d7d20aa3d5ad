"""The committed catalogue lists exactly what the installed plugins register."""

from __future__ import annotations

from pathlib import Path

from mvskit.cli import main
from mvskit.kernel.registry.catalogue import build_catalogue, catalogue_text

CATALOGUE = Path(__file__).resolve().parents[2] / "registry" / "catalogue.json"


def test_committed_catalogue_is_current() -> None:
    assert CATALOGUE.is_file(), "run `mvskit catalogue registry/catalogue.json`"
    assert CATALOGUE.read_text(encoding="utf-8") == catalogue_text(), (
        "registry/catalogue.json is stale: run `mvskit catalogue registry/catalogue.json`"
    )


def test_catalogue_entries_have_schemas() -> None:
    cat = build_catalogue()
    names = {c["name"] for c in cat["components"]}
    assert {"icg.cva", "icg.ivf_fpn", "mvskit.reg2d"} <= names
    for comp in cat["components"]:
        assert comp["config_schema"]["properties"]["type"]["default"] == comp["name"]
    assert any(c["name"] == "icg-official" for c in cat["converters"])


def test_check_mode_reports_staleness(tmp_path: Path, capsys) -> None:
    stale = tmp_path / "cat.json"
    stale.write_text("{}\n")
    assert main(["catalogue", str(stale), "--check"]) == 1
    assert main(["catalogue", str(stale)]) == 0
    assert main(["catalogue", str(stale), "--check"]) == 0
    assert main(["catalogue", "--check"]) == 2  # nothing to check
