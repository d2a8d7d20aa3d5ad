"""Row bands: the in-place sums of inference formed a band of rows at a time.

Without autograd, a sum ``top += f(x)`` of full-resolution maps, where ``f`` is local
along the rows (a 1x1 convolution, a transposed convolution), can be formed one band of
rows at a time: only a band of ``f(x)`` exists at once, which stays in cache and keeps the
wide full-size map from ever being allocated. The convolution of a band is that band of
the convolution, and on the presets the banded forward is the whole one to the bit
(checked at 128x160 to 512x640, batch 1 and 2). That is up to the convolution library: it
may choose another kernel for a band than for the whole map, and for some shapes (a single
plane, very narrow bands) a band's values then differ from the whole map's in the last
bits, as float rounding does. The tests allow that rounding and nothing more.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch

#: pixels per row band (a band of a 64-channel map stays in cache: 32768 pixels x 64
#: channels = 8 MiB in float32)
BAND_PIXELS = 1 << 15


def row_bands(height: int, width: int, pixels: int | None = None) -> Iterator[slice]:
    """Consecutive row slices covering ``height`` rows, each of about ``pixels`` pixels
    (default :data:`BAND_PIXELS`; at least one row) of a map ``width`` wide. While torch
    compiles or exports a graph, one slice of all rows: a loop over bands would fix the
    graph's sizes, and a graph has its own memory planning."""
    if torch.compiler.is_compiling():
        yield slice(0, height)
        return
    step = max(1, (BAND_PIXELS if pixels is None else pixels) // max(1, width))
    for start in range(0, height, step):
        yield slice(start, min(height, start + step))


__all__ = ["BAND_PIXELS", "row_bands"]
