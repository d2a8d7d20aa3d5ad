"""Training augmentations of the official loaders, off unless asked for.

- colour jitter: brightness and contrast factors drawn uniformly from ``[1 - b, 1 + b]``
  and ``[1 - c, 1 + c]``, applied in random order to the 8-bit image with PIL's
  ``ImageEnhance`` (what torchvision's ``ColorJitter(brightness=b, contrast=c)`` does on a
  PIL image), independently for every view;
- scale: one factor per sample, uniform in ``[lo, hi]``, multiplying the camera
  translations, the depth range and the ground-truth depth (scene-scale augmentation).

Random numbers come from Python's ``random`` module, as in the official loaders, so a
loop that seeds it per sample makes every sample reproducible.
"""

from __future__ import annotations

import random

import numpy as np
from PIL import Image, ImageEnhance


def color_jitter(image: np.ndarray, brightness: float, contrast: float) -> np.ndarray:
    """A jittered copy of an ``uint8`` :math:`(H, W, 3)` image."""
    img = Image.fromarray(image)
    ops = []
    if brightness > 0:
        b = random.uniform(max(0.0, 1 - brightness), 1 + brightness)
        ops.append(lambda im: ImageEnhance.Brightness(im).enhance(b))
    if contrast > 0:
        c = random.uniform(max(0.0, 1 - contrast), 1 + contrast)
        ops.append(lambda im: ImageEnhance.Contrast(im).enhance(c))
    random.shuffle(ops)
    for op in ops:
        img = op(img)
    return np.asarray(img, dtype=np.uint8)


def draw_scale(scale_range: tuple[float, float] | None) -> float:
    """The sample's scene-scale factor (1 when augmentation is off)."""
    if scale_range is None:
        return 1.0
    lo, hi = scale_range
    if not 0 < lo <= hi:
        raise ValueError(f"scale_range must satisfy 0 < lo <= hi, got {scale_range}")
    return random.uniform(lo, hi)
