"""Textures defined in world space, so every view sees the same surface colour.

An albedo is a base colour modulated by a multi-octave sum of 3-D sinusoids
``sum_k a_k sin(w_k . p + phi_k)``: six random directions per octave, wavelengths halving
from ``max_wavelength`` down to ``min_wavelength`` (which the generator sets to a few pixel
footprints, so the images do not alias), amplitudes falling off with frequency, and a
separate colour weight per sinusoid. Shading is Lambertian under directional lights plus
an ambient term; it depends on the surface normal only, so it is the same from every view.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Texture:
    """A world-space albedo field.

    Attributes:
        base: :math:`(3,)` RGB base colour in [0, 1].
        waves: :math:`(N, 3)` wave vectors (radians per mm).
        phases: :math:`(N,)`.
        amplitudes: :math:`(N, 3)` per-channel amplitudes.
    """

    base: np.ndarray
    waves: np.ndarray
    phases: np.ndarray
    amplitudes: np.ndarray

    def albedo(self, points: np.ndarray) -> np.ndarray:
        """:math:`(M, 3)` albedo in [0, 1] at world points :math:`(M, 3)`."""
        phase = points @ self.waves.T + self.phases
        modulation = np.sin(phase.astype(np.float32)) @ self.amplitudes.astype(np.float32)
        return np.clip(self.base * (1.0 + modulation), 0.0, 1.0)


def random_texture(
    rng: np.random.Generator,
    min_wavelength: float,
    max_wavelength: float = 160.0,
    per_octave: int = 6,
) -> Texture:
    """A random texture (see the module docstring)."""
    hue, sat, val = rng.uniform(0, 1), rng.uniform(0.2, 0.8), rng.uniform(0.45, 0.8)
    base = np.array(colorsys.hsv_to_rgb(hue, sat, val))
    octaves = max(1, int(np.floor(np.log2(max_wavelength / min_wavelength))) + 1)
    waves, amps = [], []
    for o in range(octaves):
        wavelength = max_wavelength / 2**o
        d = rng.normal(size=(per_octave, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        lam = wavelength * rng.uniform(0.8, 1.25, size=(per_octave, 1))
        waves.append(d * (2 * np.pi / lam))
        weight = 0.55 * (wavelength / max_wavelength) ** 0.35 / np.sqrt(per_octave * octaves)
        colour = rng.uniform(0.3, 1.0, size=(per_octave, 3))
        amps.append(weight * colour * rng.choice([-1.0, 1.0], size=(per_octave, 1)))
    waves_a = np.concatenate(waves)
    return Texture(
        base, waves_a, rng.uniform(0, 2 * np.pi, size=len(waves_a)), np.concatenate(amps)
    )


@dataclass(frozen=True)
class Lighting:
    """Directional lights (unit vectors pointing *towards* the lights) and ambient."""

    directions: np.ndarray
    intensities: np.ndarray
    ambient: float

    def shade(self, normals: np.ndarray) -> np.ndarray:
        """:math:`(M,)` Lambertian irradiance for unit normals :math:`(M, 3)`."""
        cos = np.clip(normals @ self.directions.T, 0.0, None)
        return self.ambient + cos @ self.intensities


def random_lighting(rng: np.random.Generator, towards: np.ndarray, count: int = 3) -> Lighting:
    """``count`` lights in the hemisphere around ``towards`` (a unit vector from the scene
    to the cameras), total intensity about 0.8, ambient 0.25."""
    dirs = []
    for _ in range(count):
        d = towards + rng.normal(scale=0.6, size=3)
        dirs.append(d / np.linalg.norm(d))
    intensity = rng.uniform(0.5, 1.0, size=count)
    intensity *= 0.8 / intensity.sum()
    return Lighting(np.stack(dirs), intensity, 0.25)
