"""A forward's floating-point operations, and how its rate compares with the CPU's peak.

:func:`count_flops` runs one forward under :class:`torch.utils.flop_counter.FlopCounterMode`,
which counts the multiply-adds of convolutions, transposed convolutions and matrix
products as two operations each. Sampling (``grid_sample``), interpolation, softmax and
the elementwise operations are not counted: the count is the work a FLOP-bound limit
applies to, and a lower bound on all the work.

:func:`nominal_peak` is the float32 peak of one core from what Linux reports: the vector
width of the kernels torch runs (``torch.backends.cpu.get_cpu_capability()``: 8 float32
lanes for AVX2, 16 for AVX-512), the fused multiply-add instructions (``fma`` in
``/proc/cpuinfo``), two FMA units per core (what current x86 server cores have; Linux
does not report it) and the clock ``cpu MHz`` reports. A forward's rate divided by
``threads`` times that peak is how far it is from the FLOP-bound limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

#: FMA units per core assumed by :func:`nominal_peak`
FMA_UNITS = 2

_LANES = {"AVX512": 16, "AVX2": 8}


def count_flops(network: torch.nn.Module, batch: Any) -> int:
    """Floating-point operations of ``network(batch)`` in eval mode without autograd,
    as :class:`~torch.utils.flop_counter.FlopCounterMode` counts them."""
    # lazy: the FLOP counter imports torch's sympy-based shape machinery, for this only
    from torch.utils.flop_counter import FlopCounterMode

    network.eval()
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        network(batch)
    return int(counter.get_total_flops())


@dataclass(frozen=True)
class CpuPeak:
    """A nominal float32 peak of one core."""

    gflops: float  # per core
    lanes: int
    ghz: float

    def describe(self) -> str:
        return (
            f"nominal float32 peak {self.gflops:.0f} GFLOP/s per core ({self.lanes} lanes x "
            f"{FMA_UNITS} FMA units x 2 x {self.ghz:.2f} GHz; the FMA unit count is assumed)"
        )


def nominal_peak(cpuinfo: str | Path = "/proc/cpuinfo") -> CpuPeak | None:
    """The nominal peak of one core, or None where ``cpuinfo`` cannot be read or lacks a
    clock or the ``fma`` flag, or torch's kernels use no AVX2 / AVX-512."""
    lanes = _LANES.get(torch.backends.cpu.get_cpu_capability())
    try:
        text = Path(cpuinfo).read_text(encoding="utf-8")
    except OSError:
        return None
    mhz: float | None = None
    flags: set[str] = set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "cpu MHz" and mhz is None:
            try:
                mhz = float(value)
            except ValueError:
                mhz = None
        elif key == "flags" and not flags:
            flags = set(value.split())
    if lanes is None or mhz is None or mhz <= 0 or "fma" not in flags:
        return None
    ghz = mhz / 1000
    return CpuPeak(gflops=lanes * FMA_UNITS * 2 * ghz, lanes=lanes, ghz=ghz)


__all__ = ["FMA_UNITS", "CpuPeak", "count_flops", "nominal_peak"]
