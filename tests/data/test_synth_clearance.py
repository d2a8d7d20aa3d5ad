"""No synthetic surface comes close to any camera, whatever the image aspect and rig."""

from __future__ import annotations

import numpy as np
import pytest

from mvskit.synth.generate import _render_view
from mvskit.synth.rig import dtu_like_rig
from mvskit.synth.scene import CAMERA_CLEARANCE, random_scene


@pytest.mark.parametrize("size", [(64, 96), (64, 160), (96, 64)])
@pytest.mark.parametrize("seed", [1, 2])
def test_every_view_sees_surfaces_beyond_the_clearance(size, seed) -> None:
    rig = dtu_like_rig(np.random.default_rng([seed, 2**31]), 5, size)
    for k in range(4):  # the scene that once put a floor through a source camera is k=3
        scene = random_scene(np.random.default_rng([seed, k]), rig, min_wavelength=4.0)
        for v in range(rig.num_views):
            view = _render_view(scene, rig, v, 1, None, keep_hits=False)
            hit = view.depth[view.depth > 0]
            assert hit.size and hit.min() > CAMERA_CLEARANCE * 0.5, (seed, size, k, v)
