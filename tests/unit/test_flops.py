"""FLOP counts of a forward and the CPU's nominal peak (``mvskit.profiling.flops``)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from mvskit.profiling import flops
from mvskit.profiling.forward import BenchResult, format_results

CPUINFO = """processor\t: 0
model name\t: Some CPU
cpu MHz\t\t: 2445.412
flags\t\t: fpu sse sse2 avx fma avx2
processor\t: 1
cpu MHz\t\t: 1200.000
flags\t\t: fpu
"""


class _Convs(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.a = nn.Conv2d(3, 8, 3, padding=1, bias=False)
        self.b = nn.Conv2d(8, 4, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.b(torch.relu(self.a(x)))


def test_a_forward_counts_two_operations_per_multiply_add() -> None:
    x = torch.rand(2, 3, 10, 12)
    pixels = 2 * 10 * 12
    want = 2 * pixels * (8 * 3 * 9 + 4 * 8)
    assert flops.count_flops(_Convs(), x) == want


def _cpuinfo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, text: str, capability: str) -> Path:
    """``text`` as a cpuinfo file, with torch reporting ``capability``."""
    info = tmp_path / "cpuinfo"
    info.write_text(text)
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: capability)
    return info


@pytest.mark.parametrize(("capability", "lanes"), [("AVX2", 8), ("AVX512", 16)])
def test_nominal_peak_is_lanes_times_fma_units_times_two_times_the_clock(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capability: str, lanes: int
) -> None:
    peak = flops.nominal_peak(_cpuinfo(tmp_path, monkeypatch, CPUINFO, capability))
    assert peak is not None
    assert peak.lanes == lanes and peak.ghz == pytest.approx(2.445412)  # the first core's
    assert peak.gflops == pytest.approx(lanes * flops.FMA_UNITS * 2 * 2.445412)
    assert f"{peak.gflops:.0f} GFLOP/s per core" in peak.describe()


@pytest.mark.parametrize(
    ("text", "capability"),
    [
        (CPUINFO.replace(" fma", ""), "AVX2"),  # no fused multiply-add
        (CPUINFO.replace("cpu MHz", "bogomips"), "AVX2"),  # no clock
        (CPUINFO, "DEFAULT"),  # torch runs no AVX kernels
    ],
)
def test_no_nominal_peak_without_fma_clock_or_avx(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, text: str, capability: str
) -> None:
    assert flops.nominal_peak(_cpuinfo(tmp_path, monkeypatch, text, capability)) is None
    assert flops.nominal_peak(tmp_path / "missing") is None


def _result(times: list[float], threads: int, count: int | None) -> BenchResult:
    return BenchResult(
        label="net",
        threads=threads,
        size=(8, 8),
        views=2,
        batch=1,
        parameters=1,
        times_s=times,
        cpu_times_s=times,
        rss_before_mib=1.0,
        peak_rss_mib=2.0,
        flops=count,
    )


def test_the_table_gives_the_rate_and_its_share_of_the_peak() -> None:
    peak = flops.CpuPeak(gflops=80.0, lanes=8, ghz=2.5)
    table = format_results(
        [_result([2.0], 1, 40 * 10**9), _result([1.0], 2, 40 * 10**9)], peak=peak
    )
    head, _, one, two = table.splitlines()
    assert "GFLOP" in head and "GFLOP/s" in head and "of peak" in head
    # 40 GFLOP in 2 s = 20 GFLOP/s = 25 % of one core's 80; in 1 s on 2 threads: 40 = 25 %
    assert one.split()[-3:] == ["40.0", "20.0", "25%"]
    assert two.split()[-3:] == ["40.0", "40.0", "25%"]
    plain = format_results([_result([2.0], 1, None)], peak=peak)
    assert "GFLOP" not in plain
    unknown = format_results([_result([2.0], 1, 40 * 10**9)], peak=None)
    assert unknown.splitlines()[2].split()[-3:] == ["40.0", "20.0", "-"]
