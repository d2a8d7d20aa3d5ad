"""Colour previews: robust ranges, invalid pixels, contact sheets."""

from __future__ import annotations

import numpy as np
import pytest

from mvskit.inference.previews import (
    confidence_preview,
    contact_sheet,
    depth_preview,
    robust_range,
    to_uint8_image,
)


def test_robust_range_ignores_outliers_and_invalid_pixels() -> None:
    depth = np.linspace(500, 600, 1000).reshape(20, 50)
    depth[0, :5] = 1e6  # a few wild values
    valid = np.ones_like(depth, bool)
    valid[1] = False
    lo, hi = robust_range(depth, valid)
    assert 500 <= lo < 505 and 595 < hi <= 600
    assert robust_range(depth, np.zeros_like(valid)) is None


def test_depth_preview_colours_and_blacks_out_invalid() -> None:
    depth = np.tile(np.linspace(1.0, 2.0, 64), (8, 1))
    depth[:, :4] = 0  # unknown
    rgb = depth_preview(depth)
    assert rgb.shape == (8, 64, 3) and rgb.dtype == np.uint8
    assert (rgb[:, :4] == 0).all()
    assert not np.array_equal(rgb[0, 10], rgb[0, 60])  # near and far differ
    assert np.array_equal(rgb[0, 10], rgb[5, 10])
    assert (depth_preview(np.zeros((4, 4))) == 0).all()


def test_confidence_preview_is_monotone_in_brightness() -> None:
    rgb = confidence_preview(np.linspace(0, 1, 16).reshape(1, 16)).astype(int).sum(-1)[0]
    assert (np.diff(rgb) >= 0).all() and rgb[-1] > rgb[0]


def test_contact_sheet_layout() -> None:
    a = np.zeros((20, 30, 3), np.uint8)
    b = np.full((10, 10, 3), 255, np.uint8)
    sheet = contact_sheet([("a", a), ("b", b)], gap=4, title_height=16)
    assert sheet.shape == (36, 30 + 4 + 20, 3)
    with pytest.raises(ValueError, match="expected uint8"):
        contact_sheet([("x", a.astype(float))])


def test_to_uint8_image() -> None:
    chw = np.stack([np.zeros((2, 3)), np.full((2, 3), 0.5), np.ones((2, 3))])
    img = to_uint8_image(chw)
    assert img.shape == (2, 3, 3) and tuple(img[0, 0]) == (0, 128, 255)
