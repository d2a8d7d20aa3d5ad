"""Depth ranges (and hypothesis lists) from a camera file's depth line.

The interval comes from the line as the official loaders read it: ``DEPTH_INTERVAL``, or,
when the line has ``NUM_DEPTH``, ``int(NUM_DEPTH) * DEPTH_INTERVAL / num_depth`` (the
official ``num_depth`` is 192); then it is multiplied by ``interval_scale`` (1.06 in every
official DTU setting). The far end depends on the rule:

- ``"arange"``: the official test loaders' float32
  ``numpy.arange(min, min + interval * (num_depth - 0.5), interval)``. It accumulates
  float32 rounding: for DTU (425 mm, 2.5 mm x 1.06) the last value is 931.1488, not
  931.15. The range is its first and last value, and the whole list is kept as
  ``depth_values``.
- ``"half"``: ``[min, min + interval * (num_depth - 0.5)]`` (GeoMVSNet's DTU test loader).
- ``"full"``: ``[min, min + interval * num_depth]`` (the official training loaders).
- ``"file"``: ``[min, last value of the line]`` (Tanks and Temples, BlendedMVS, and files
  written with ``DEPTH_MAX``); a three-value line ends with ``NUM_DEPTH`` and is refused.

Every rule multiplies by the augmentation scale (1 when off) last, as the training loaders
do.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from mvskit.io.cam import Camera
from mvskit.io.checks import depth_range_problem
from mvskit.io.errors import DataError

DepthEnd = Literal["arange", "half", "full", "file"]
DEPTH_ENDS: tuple[str, ...] = ("arange", "half", "full", "file")


def depth_interval(cam: Camera, num_depth: int = 192, interval_scale: float = 1.0) -> float:
    """The official interval of a camera's depth line (see the module docstring)."""
    if cam.depth_min is None or cam.depth_interval is None:
        raise DataError(cam.path, "the camera file has no depth line")
    interval = cam.depth_interval
    if len(cam.depth_line) >= 3:
        depth_max = cam.depth_min + int(float(cam.depth_line[2])) * interval
        interval = (depth_max - cam.depth_min) / num_depth
    return interval * interval_scale


def depth_hypotheses(
    cam: Camera,
    rule: DepthEnd = "arange",
    num_depth: int = 192,
    interval_scale: float = 1.0,
    scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray | None]:
    """``(depth_range (2,), depth_values (num_depth,) or None)`` as float32.

    Raises:
        DataError: the resulting range is empty, negative or inverted (naming the camera
            file), or ``rule`` is unknown.
    """
    if rule not in DEPTH_ENDS:
        raise ValueError(f"depth rule {rule!r} is not one of {', '.join(DEPTH_ENDS)}")
    if cam.depth_min is None:
        raise DataError(cam.path, "the camera file has no depth line")
    depth_min = cam.depth_min
    values = None
    if rule == "file":
        if len(cam.depth_line) == 3:  # the last value is NUM_DEPTH, not a depth
            raise DataError(
                cam.path,
                "depth rule 'file' reads the far end from the last value of the depth line, "
                "but this line is 'DEPTH_MIN DEPTH_INTERVAL NUM_DEPTH' without DEPTH_MAX "
                "(choose depth_end 'arange', 'half' or 'full')",
                cam.depth_line_no or None,
            )
        rng = np.array([depth_min * scale, cam.depth_line[-1] * scale], dtype=np.float32)
    else:
        interval = depth_interval(cam, num_depth, interval_scale)
        if rule == "arange":
            values = np.arange(
                depth_min, interval * (num_depth - 0.5) + depth_min, interval, dtype=np.float32
            )
            if scale != 1.0:
                values = (values * scale).astype(np.float32)
            rng = np.array([values[0], values[-1]], dtype=np.float32)
        else:
            steps = num_depth - 0.5 if rule == "half" else num_depth
            depth_max = interval * steps + depth_min
            rng = np.array([depth_min * scale, depth_max * scale], dtype=np.float32)
    problem = depth_range_problem(float(rng[0]), float(rng[1]))
    if problem:
        raise DataError(cam.path, f"{problem} (depth rule {rule!r})", cam.depth_line_no or None)
    return rng, values
