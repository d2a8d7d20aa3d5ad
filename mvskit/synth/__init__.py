"""Synthetic multi-view scenes with exact ground truth (the default dataset of every demo
and test): :func:`generate` renders textured scenes with open3d ray casting and writes them
in the MVSNet test layout and the DTU training layout, plus a ground-truth point cloud per
scene; with ``phenomena``, known failure cases of MVS and a mask for each
(:mod:`mvskit.synth.phenomena`). See ``docs/synthetic.md``."""

from mvskit.synth.generate import SynthDataset, generate
from mvskit.synth.phenomena import PhenomenaSettings, parse_phenomena
from mvskit.synth.render import cast, render_depth, render_images
from mvskit.synth.rig import Rig, dtu_like_rig
from mvskit.synth.scene import Scene, random_scene

__all__ = [
    "PhenomenaSettings",
    "Rig",
    "Scene",
    "SynthDataset",
    "cast",
    "dtu_like_rig",
    "generate",
    "parse_phenomena",
    "random_scene",
    "render_depth",
    "render_images",
]
