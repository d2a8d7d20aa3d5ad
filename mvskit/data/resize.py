"""Resolution policies: resize and crop images with their intrinsics (and ground truth).

Intrinsics follow :func:`mvskit.geometry.camera.scale_intrinsics`. With
``pixel_centres=False`` rows 0 and 1 of ``K`` are multiplied by the size ratio, which is
what the official loaders do (their images are resized by OpenCV, whose pixel-centre
convention would call for ``cx' = s (cx + 0.5) - 0.5``; the official code leaves out the
half pixel, and parity needs that). ``pixel_centres=True`` keeps image and camera aligned
exactly. Cropping shifts the principal point (``crop_intrinsics``). Depth maps and masks
are resampled by nearest neighbour: the strided rule (OpenCV ``INTER_NEAREST``, source pixel
``floor(i / s)``) with ``pixel_centres=False``, the centred rule (``INTER_NEAREST_EXACT``)
otherwise.

Padding to the network's stride is not a data concern: ``CascadeMVSNet.pad_batch`` pads
any size and crops the outputs back.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

import cv2
import numpy as np

Mode = Literal["none", "official", "size", "scale", "fit", "crop"]
MODES: tuple[str, ...] = ("none", "official", "size", "scale", "fit", "crop")


@dataclass(frozen=True)
class ResizePlan:
    """What to do to one image of size ``(h, w)``: resize to ``resized`` (``None``: keep),
    then crop ``crop = (top, left, height, width)`` (``None``: keep)."""

    source: tuple[int, int]
    resized: tuple[int, int] | None
    crop: tuple[int, int, int, int] | None
    pixel_centres: bool
    interpolation: int

    @property
    def output(self) -> tuple[int, int]:
        if self.crop is not None:
            return self.crop[2], self.crop[3]
        return self.resized or self.source

    @property
    def identity(self) -> bool:
        return self.resized is None and self.crop is None

    def image(self, image: np.ndarray) -> np.ndarray:
        """Applies the plan to an :math:`(H, W, C)` image (float32 stays float32)."""
        if self.resized is not None:
            h, w = self.resized
            image = cv2.resize(image, (w, h), interpolation=self.interpolation)
        if self.crop is not None:
            top, left, h, w = self.crop
            image = image[top : top + h, left : left + w]
        return np.ascontiguousarray(image)

    def map(self, values: np.ndarray) -> np.ndarray:
        """Applies the plan to a depth map or mask :math:`(H, W)` by nearest neighbour."""
        if self.resized is not None:
            h, w = self.resized
            nearest = cv2.INTER_NEAREST_EXACT if self.pixel_centres else cv2.INTER_NEAREST
            dtype = values.dtype
            src = values.astype(np.uint8) if dtype == np.bool_ else values
            values = cv2.resize(src, (w, h), interpolation=nearest).astype(dtype)
        if self.crop is not None:
            top, left, h, w = self.crop
            values = values[top : top + h, left : left + w]
        return np.ascontiguousarray(values)

    def intrinsics(self, K: np.ndarray) -> np.ndarray:
        """The intrinsics :math:`(3, 3)` of the planned image.

        In the official (strided) mode the float32 rows are multiplied by the float32 ratio,
        bit for bit what the official loaders compute.
        """
        K = np.array(K, dtype=np.float32)
        if self.resized is not None:
            (h0, w0), (h1, w1) = self.source, self.resized
            sx, sy = w1 / w0, h1 / h0
            if self.pixel_centres:
                K64 = K.astype(np.float64)
                K64[0] *= sx
                K64[1] *= sy
                K64[0, 2] += 0.5 * sx - 0.5
                K64[1, 2] += 0.5 * sy - 0.5
                K = K64.astype(np.float32)
            else:
                K[0] *= np.float32(sx)
                K[1] *= np.float32(sy)
        if self.crop is not None:
            top, left = self.crop[0], self.crop[1]
            K[0, 2] -= np.float32(left)
            K[1, 2] -= np.float32(top)
        return K


@dataclass(frozen=True)
class Resize:
    """A resolution policy. Build it with the class methods:

    - :meth:`none`: keep every image as it is (the default).
    - :meth:`official`: the official test loaders' rule: fit inside ``max_h`` x ``max_w``
      (scale ``max_h / h``, or ``max_w / w`` when the width would overflow), then round
      each side down to a multiple of ``multiple`` (64) by resizing, so x and y may be
      scaled differently; intrinsics without the half-pixel shift.
    - :meth:`size`: resize to exactly ``height`` x ``width``.
    - :meth:`scale`: resize by a factor.
    - :meth:`fit`: scale down (aspect kept) to fit inside ``max_h`` x ``max_w``.
    - :meth:`crop`: centre crop to ``height`` x ``width``, or to the largest multiple of
      ``multiple`` (Tanks and Temples' 1920x1080 -> 1920x1024).

    ``size``, ``scale`` and ``fit`` take ``crop_multiple`` to centre-crop the result to a
    multiple afterwards. :meth:`parse` reads a policy from a string such as
    ``"official:864x1152"``, ``"size:512x640"``, ``"scale:0.5"``, ``"fit:600x800"``,
    ``"crop:64"`` or ``"crop:1024x1920"``, or from a dict of the fields.
    """

    mode: Mode = "none"
    height: int | None = None
    width: int | None = None
    factor: float | None = None
    multiple: int = 64
    crop_multiple: int | None = None
    pixel_centres: bool | None = None
    interpolation: Literal["linear", "area"] = "linear"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"resize mode {self.mode!r} is not one of {', '.join(MODES)}")
        needs_size = {"official", "size", "fit"}
        if self.mode in needs_size and (not self.height or not self.width):
            raise ValueError(f"resize mode {self.mode!r} needs a height and a width")
        if self.mode == "scale" and not (self.factor and self.factor > 0):
            raise ValueError("resize mode 'scale' needs a positive factor")
        for name in ("height", "width", "multiple", "crop_multiple"):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise ValueError(f"resize {name} must be positive, got {value}")

    # --- constructors -------------------------------------------------------------
    @classmethod
    def none(cls) -> Resize:
        return cls("none")

    @classmethod
    def official(cls, max_h: int = 864, max_w: int = 1152, multiple: int = 64) -> Resize:
        return cls("official", max_h, max_w, multiple=multiple, pixel_centres=False)

    @classmethod
    def size(cls, height: int, width: int, **options: Any) -> Resize:
        return cls("size", height, width, **options)

    @classmethod
    def scale(cls, factor: float, **options: Any) -> Resize:
        return cls("scale", factor=factor, **options)

    @classmethod
    def fit(cls, max_h: int, max_w: int, **options: Any) -> Resize:
        return cls("fit", max_h, max_w, **options)

    @classmethod
    def crop(cls, height: int | None = None, width: int | None = None, multiple: int = 64):
        return cls("crop", height, width, multiple=multiple)

    @classmethod
    def parse(cls, spec: Resize | str | dict[str, Any] | None) -> Resize:
        """A policy from a :class:`Resize`, ``None`` (keep), a dict of fields or a string
        ``MODE[:ARGS]`` (see the class docstring)."""
        if spec is None:
            return cls.none()
        if isinstance(spec, Resize):
            return spec
        if isinstance(spec, dict):
            return cls(**spec)
        if not isinstance(spec, str):
            raise TypeError(f"resize: expected a Resize, str or dict, got {type(spec).__name__}")
        mode, _, args = spec.partition(":")
        mode = mode.strip()
        try:
            if mode == "none" and not args:
                return cls.none()
            if mode == "scale":
                return cls.scale(float(args))
            if mode == "crop" and "x" not in args:
                return cls.crop(multiple=int(args) if args else 64)
            h, w = (int(v) for v in args.lower().split("x"))
        except ValueError:
            raise ValueError(
                f"cannot read the resize policy {spec!r}: expected e.g. 'official:864x1152', "
                "'size:512x640', 'scale:0.5', 'fit:600x800', 'crop:64', 'crop:1024x1920' "
                "or 'none'"
            ) from None
        if mode == "official":
            return cls.official(h, w)
        if mode in ("size", "fit", "crop"):
            return cls(mode, h, w)  # type: ignore[arg-type]
        raise ValueError(f"resize mode {mode!r} is not one of {', '.join(MODES)}")

    def with_size(self, height: int, width: int) -> Resize:
        """The same conventions, resizing to exactly ``height`` x ``width``."""
        return replace(self, mode="size", height=height, width=width, crop_multiple=None)

    # --- planning -----------------------------------------------------------------
    @property
    def centred(self) -> bool:
        if self.pixel_centres is not None:
            return self.pixel_centres
        return self.mode != "official"

    def plan(self, height: int, width: int) -> ResizePlan:
        """What this policy does to an image of ``height`` x ``width``."""
        h, w = height, width
        resized: tuple[int, int] | None = None
        crop: tuple[int, int, int, int] | None = None
        if self.mode == "official":
            assert self.height and self.width
            base = self.multiple
            if h > self.height or w > self.width:
                scale = 1.0 * self.height / h
                if scale * w > self.width:
                    scale = 1.0 * self.width / w
                new_w, new_h = scale * w // base * base, scale * h // base * base
            else:
                new_w, new_h = 1.0 * w // base * base, 1.0 * h // base * base
            if new_w <= 0 or new_h <= 0:
                raise ValueError(
                    f"resize 'official': a {h}x{w} image is smaller than one {base}-pixel "
                    "block after scaling"
                )
            resized = (int(new_h), int(new_w))
        elif self.mode == "size":
            assert self.height and self.width
            resized = (self.height, self.width)
        elif self.mode == "scale":
            assert self.factor
            resized = (max(1, round(h * self.factor)), max(1, round(w * self.factor)))
        elif self.mode == "fit":
            assert self.height and self.width
            s = min(self.height / h, self.width / w, 1.0)
            if s < 1.0:
                resized = (max(1, round(h * s)), max(1, round(w * s)))
        elif self.mode == "crop":
            ch = self.height or (h // self.multiple) * self.multiple
            cw = self.width or (w // self.multiple) * self.multiple
            crop = _centre_crop(h, w, ch, cw)
        if self.crop_multiple and self.mode in ("size", "scale", "fit"):
            rh, rw = resized or (h, w)
            m = self.crop_multiple
            crop = _centre_crop(rh, rw, (rh // m) * m, (rw // m) * m)
        if resized == (h, w):
            resized = None
        if crop is not None and crop[0] == crop[1] == 0 and crop[2:] == (resized or (h, w)):
            crop = None
        interpolation = cv2.INTER_AREA if self.interpolation == "area" else cv2.INTER_LINEAR
        return ResizePlan((h, w), resized, crop, self.centred, interpolation)


def _centre_crop(h: int, w: int, ch: int, cw: int) -> tuple[int, int, int, int]:
    if ch <= 0 or cw <= 0 or ch > h or cw > w:
        raise ValueError(f"cannot crop a {h}x{w} image to {ch}x{cw}")
    return ((h - ch) // 2, (w - cw) // 2, ch, cw)


def official_size(height: int, width: int, max_h: int, max_w: int, base: int = 64):
    """The ``(H, W)`` the official test loaders give an image of ``height`` x ``width``."""
    return Resize.official(max_h, max_w, base).plan(height, width).output
