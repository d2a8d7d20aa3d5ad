"""Bilinear sampling of depth maps with OpenCV ``remap`` semantics.

Convention: ``x`` is the column and ``y`` the row, integer coordinates are pixel centres
(``cv2.remap``'s convention, which is also ``grid_sample(align_corners=True)``'s); taps
outside the image read 0 (``BORDER_CONSTANT``), so a position partly outside is blended
with zero, and a non-finite position gives 0 (OpenCV itself returns 0 or NaN there,
depending on where the pixel falls in its vectorised loop).

Two numerics are provided, because the official fusion results depend on the OpenCV
version that produced them:

- ``"opencv5"`` (OpenCV 5.x): exact weights, ``t0 = fma(fx, v01 - v00, v00)``,
  ``t1 = fma(fx, v11 - v10, v10)``, ``out = fma(fy, t1 - t0, t0)`` in float32 with
  ``fx = x - floor(x)``. With ``exact_fma`` the fused multiply-adds are exact: float32
  ``addcmul`` where a self-test shows the device fuses it (x86 CPUs with FMA do), float64
  evaluation rounded once to float32 elsewhere (the product of two float32 is exact in
  float64); either reproduces ``cv2.remap`` to the bit. Without it, float32 ``addcmul``
  is used as it comes.
- ``"opencv4"`` (OpenCV 4.x): the position is first rounded to 1/32 pixel, the four
  weights are products of those 1/32 fractions, and the taps are summed left to right in
  float32.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from torch import Tensor

RemapMode = Literal["opencv5", "opencv4"]

_TAB = 32  # OpenCV 4's INTER_TAB_SIZE
_PAD = 2  # zero frame: a clamped index always lands on two zero taps


class PaddedImages:
    """Images framed by two rows and columns of zeros, flattened for gathering; build it
    once and sample it many times.

    Args:
        images: :math:`(S, H, W)`, converted to float32.
    """

    def __init__(self, images: Tensor | Sequence[Tensor], out: Tensor | None = None) -> None:
        """``images`` may also be a sequence of :math:`(H, W)` maps of one size (written
        into the frame directly, without stacking them first). ``out``, a float32 tensor
        of at least :math:`S (H + 4) (W + 4)` elements on the images' device, is used as
        the buffer instead of a new one (fresh memory costs a page fault per 4 KiB on its
        first write, which for ten 864x1152 maps is more than the copy itself)."""
        maps = list(images) if not isinstance(images, Tensor) else None
        if maps is not None:
            shapes = {tuple(m.shape) for m in maps}
            if not maps or len(shapes) != 1 or len(next(iter(shapes))) != 2:
                raise ValueError(f"expected (H, W) maps of one size, got shapes {sorted(shapes)}")
            S, (H, W), like = len(maps), maps[0].shape, maps[0]
        else:
            assert isinstance(images, Tensor)
            if images.dim() != 3:
                raise ValueError(f"expected images of shape (S, H, W), got {tuple(images.shape)}")
            (S, H, W), like = images.shape, images
        # one pass over the buffer: zero the frame, copy the interior
        size = (S, H + 2 * _PAD, W + 2 * _PAD)
        if out is not None:
            if out.dtype != torch.float32 or out.device != like.device:
                raise ValueError(
                    f"out: expected a float32 buffer on {like.device}, got {out.dtype} on "
                    f"{out.device}"
                )
            need = self.buffer_size(S, H, W)
            if out.numel() < need:
                raise ValueError(f"out: {out.numel()} elements, too few for padded {size}")
            padded = out.reshape(-1)[:need].view(size)
        else:
            padded = like.new_empty(size, dtype=torch.float32)
        padded[:, :_PAD].zero_()
        padded[:, -_PAD:].zero_()
        padded[:, _PAD:-_PAD, :_PAD].zero_()
        padded[:, _PAD:-_PAD, -_PAD:].zero_()
        if maps is not None:
            for k, m in enumerate(maps):
                padded[k, _PAD:-_PAD, _PAD:-_PAD] = m
        else:
            assert isinstance(images, Tensor)
            padded[:, _PAD:-_PAD, _PAD:-_PAD] = images
        self.flat = padded.reshape(S, -1)
        self.shape = (S, H, W)
        self.stride = W + 2 * _PAD

    @property
    def device(self) -> torch.device:
        return self.flat.device

    @staticmethod
    def buffer_size(S: int, H: int, W: int) -> int:
        """Elements of the buffer that ``S`` framed :math:`(H, W)` maps fill."""
        return S * (H + 2 * _PAD) * (W + 2 * _PAD)

    def taps(self, ix: Tensor, iy: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The taps at ``(ix, iy)``, ``(ix + 1, iy)``, ``(ix, iy + 1)`` and ``(ix + 1, iy + 1)``.

        ``ix`` in ``[-2, W]`` and ``iy`` in ``[-2, H]`` (float32 integers); the frame makes
        the taps of a clamped index zero.
        """
        Wp = self.stride
        base = (iy * Wp + ix + (_PAD * Wp + _PAD)).long()  # exact: integers below 2^24
        flat = self.flat
        return (
            flat.gather(1, base),
            flat[:, 1:].gather(1, base),
            flat[:, Wp:].gather(1, base),
            flat[:, Wp + 1 :].gather(1, base),
        )


_NATIVE_FMA: dict[str, bool] = {}


def native_fma(device: torch.device) -> bool:
    """Whether float32 ``addcmul`` rounds once (a true fused multiply-add) on ``device``."""
    key = str(device.type)
    if key not in _NATIVE_FMA:
        g = torch.Generator().manual_seed(7)
        a, b = torch.rand(4096, generator=g) * 1000, torch.rand(4096, generator=g)
        c = torch.rand(4096, generator=g) * 1000
        exact = torch.addcmul(c.double(), a.double(), b.double()).float()
        got = torch.addcmul(c.to(device), a.to(device), b.to(device)).cpu()
        _NATIVE_FMA[key] = bool(torch.equal(got, exact)) and not bool(torch.equal(a * b + c, exact))
    return _NATIVE_FMA[key]


def _fma(a: Tensor, b: Tensor, c: Tensor, exact: bool) -> Tensor:
    """``a * b + c`` on float32 tensors, rounded once when ``exact``."""
    if not exact or native_fma(a.device):
        return torch.addcmul(c, a, b)
    return torch.addcmul(c.double(), a.double(), b.double()).float()


def _finite_clamped(v: Tensor, size: int) -> Tensor:
    """Positions with non-finite values sent outside and far values brought near (every
    position moved is entirely outside the image before and after)."""
    v = torch.nan_to_num(v, nan=-8.0, posinf=-8.0, neginf=-8.0)
    return v.clamp(-8.0, size + 8.0)


def remap_bilinear(
    images: Tensor | PaddedImages,
    x: Tensor,
    y: Tensor,
    mode: RemapMode = "opencv5",
    exact_fma: bool = True,
) -> Tensor:
    """Samples each image at its own positions, as ``cv2.remap(..., INTER_LINEAR)`` does.

    Args:
        images: :math:`(S, H, W)` float32, or the same wrapped in :class:`PaddedImages`.
        x, y: :math:`(S, P)` float32 column and row positions (pixel centres at integers).
        mode: ``"opencv5"`` or ``"opencv4"`` numerics (see the module notes).
        exact_fma: evaluate OpenCV 5's fused multiply-adds exactly (float64 products).

    Returns:
        :math:`(S, P)` float32 samples.
    """
    padded = images if isinstance(images, PaddedImages) else PaddedImages(images)
    S, H, W = padded.shape
    if x.dim() != 2 or x.shape != y.shape or x.shape[0] != S:
        raise ValueError(
            f"remap_bilinear: expected positions (S, P) with S = {S}, got "
            f"{tuple(x.shape)} and {tuple(y.shape)}"
        )
    x = _finite_clamped(x.float(), W)
    y = _finite_clamped(y.float(), H)
    if mode == "opencv5":
        x0, y0 = torch.floor(x), torch.floor(y)
        fx, fy = x - x0, y - y0
        v00, v01, v10, v11 = padded.taps(x0.clamp_(-2, W), y0.clamp_(-2, H))
        t0 = _fma(fx, v01 - v00, v00, exact_fma)
        t1 = _fma(fx, v11 - v10, v10, exact_fma)
        return _fma(fy, t1 - t0, t0, exact_fma)
    if mode == "opencv4":
        qx, qy = torch.round(x * _TAB), torch.round(y * _TAB)  # half to even, as cvRound
        x0, y0 = torch.floor(qx / _TAB), torch.floor(qy / _TAB)
        wx, wy = (qx - x0 * _TAB) / _TAB, (qy - y0 * _TAB) / _TAB
        v00, v01, v10, v11 = padded.taps(x0.clamp_(-2, W), y0.clamp_(-2, H))
        w00, w01 = (1 - wy) * (1 - wx), (1 - wy) * wx
        w10, w11 = wy * (1 - wx), wy * wx
        return v00 * w00 + v01 * w01 + v10 * w10 + v11 * w11
    raise ValueError(f"remap mode must be 'opencv5' or 'opencv4', got {mode!r}")
