"""GeoMVSNet's frequency-domain depth filter (a low-pass on the centred 2-D spectrum).

For a depth map :math:`(B, h, w)`: ``X = fftshift(fft2(depth))``; with ``k_h = h / rho``
and ``k_w = w / rho``, rows ``[0, int(h/2 - k_h/2))`` and ``[int(h/2 + k_h/2), h)`` are
zeroed, then the columns likewise (Python ``int`` truncation); the result is
``|ifft2(ifftshift(X))|`` -- the **absolute value**, not the real part. ``rho = 1`` keeps
the whole spectrum (the round trip only, about 1e-7 relative error in float32); larger
``rho`` keeps less. The kept band is asymmetric, and for a side below ``2 rho`` pixels
the DC row or column itself is removed (GeoMVSNet at a 128-pixel input height does this
at its first stage). Nothing here carries a gradient through the selection of the depth,
so the filter is applied to detached depths by its callers.
"""

from __future__ import annotations

import torch
from torch import Tensor


def frequency_filter(depth: Tensor, rho: float) -> Tensor:
    """Low-pass filtered :math:`(B, h, w)` depth (see the module note); ``rho >= 1``."""
    if rho < 1:
        raise ValueError(f"the frequency filter needs rho >= 1, got {rho}")
    h, w = depth.shape[-2:]
    spectrum = torch.fft.fftshift(torch.fft.fft2(depth), dim=(-2, -1))
    k_h, k_w = h / rho, w / rho
    spectrum[..., : int(h / 2 - k_h / 2), :] = 0
    spectrum[..., int(h / 2 + k_h / 2) :, :] = 0
    spectrum[..., :, : int(w / 2 - k_w / 2)] = 0
    spectrum[..., :, int(w / 2 + k_w / 2) :] = 0
    return torch.fft.ifft2(torch.fft.ifftshift(spectrum, dim=(-2, -1))).abs()
