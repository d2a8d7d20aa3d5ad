"""The official-op-structure references of the MVSTER and GeoMVSNet benchmarks compute what
mvskit's networks compute with the same weights (``bench_baselines_forward.py --check``)."""

from __future__ import annotations

import pytest

from benchmarks.baselines_reference import CONFIGS
from benchmarks.bench_baselines_forward import MIN_EQUAL, check, compare


@pytest.mark.parametrize("config", CONFIGS)
def test_reference_structure_matches_mvskit(config: str) -> None:
    stages = compare((64, 128), 3, config)
    assert len(stages) == 4
    assert stages[0][0] == 1.0, stages
    assert all(same >= MIN_EQUAL for same, _ in stages), stages
    assert all(err < 1e-4 for _, err in stages), stages


def test_check_reports_every_stage(capsys: pytest.CaptureFixture[str]) -> None:
    assert check((64, 64), 3, "mvster")
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == [
        f"check mvster stage {s}" for s in range(1, 5)
    ]
