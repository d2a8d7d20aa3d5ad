"""Textures defined in world space, so every view sees the same surface colour.

An albedo is a base colour modulated by a multi-octave sum of 3-D sinusoids
``sum_k a_k sin(w_k . p + phi_k)``: six random directions per octave, wavelengths halving
from ``max_wavelength`` down to ``min_wavelength`` (which the generator sets to a few pixel
footprints, so the images do not alias), amplitudes falling off with frequency, and a
separate colour weight per sinusoid. Shading is Lambertian under directional lights plus
an ambient term; it depends on the surface normal only, so it is the same from every view.

:class:`Appearance` holds the image-only phenomena (:mod:`mvskit.synth.phenomena`):
texture-less and repetitive :class:`Patches` over the albedo, and a view-dependent
highlight.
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


@dataclass(frozen=True)
class Patches:
    """Balls in world space (``centers`` :math:`(N, 3)`, ``radii`` :math:`(N,)`, mm); a
    surface point is in a patch when it lies inside one of them."""

    centers: np.ndarray
    radii: np.ndarray

    def index(self, points: np.ndarray) -> np.ndarray:
        """:math:`(M,)` index of the last ball holding each point, -1 for none (and for
        NaN points)."""
        out = np.full(len(points), -1, dtype=np.int64)
        for i, (c, r) in enumerate(zip(self.centers, self.radii, strict=True)):
            d2 = np.sum((points - c) ** 2, axis=1)
            out[d2 <= r * r] = i
        return out

    def inside(self, points: np.ndarray) -> np.ndarray:
        return self.index(points) >= 0


@dataclass(frozen=True)
class Appearance:
    """Changes to the images only (the geometry, and so the depth, is untouched).

    Attributes:
        textureless: patches whose albedo is the object's constant base colour.
        repetitive: patches whose albedo is a periodic pattern
            ``colour_i (1 + contrast sin(k_i a_1 . (p - c_i)) sin(k_i a_2 . (p - c_i)))``
            (a checkerboard of period ``2 pi / k_i`` mm along the two axes); drawn over
            the texture-less patches where both hold a point.
        pattern_axes: :math:`(2, 3)` unit axes ``a_1, a_2`` (world).
        pattern_waves: :math:`(N,)` wave numbers ``k_i`` (radians per mm).
        pattern_colours: :math:`(N, 3)` RGB in [0, 1].
        pattern_contrast: the pattern's relative amplitude.
        specular_light: :math:`(3,)` unit vector towards a white light that adds a
            Blinn-Phong highlight ``strength max(0, n . h)^shininess`` (``h`` the half
            vector of the light and the view direction) to every surface, identical in
            every lighting variant; ``None`` for none.
    """

    textureless: Patches | None = None
    repetitive: Patches | None = None
    pattern_axes: np.ndarray | None = None
    pattern_waves: np.ndarray | None = None
    pattern_colours: np.ndarray | None = None
    pattern_contrast: float = 0.8
    specular_light: np.ndarray | None = None
    specular_strength: float = 0.0
    specular_shininess: float = 1.0

    def albedo(self, albedo: np.ndarray, points: np.ndarray, base: np.ndarray) -> np.ndarray:
        """``albedo`` :math:`(M, 3)` of an object of base colour ``base`` at ``points``,
        with the texture-less and repetitive patches applied."""
        out = albedo.copy()
        if self.textureless is not None:
            out[self.textureless.inside(points)] = np.asarray(base, dtype=out.dtype)
        if self.repetitive is not None:
            which = self.repetitive.index(points)
            sel = which >= 0
            if np.any(sel):
                assert self.pattern_axes is not None and self.pattern_waves is not None
                assert self.pattern_colours is not None
                i = which[sel]
                rel = points[sel] - self.repetitive.centers[i]
                k = self.pattern_waves[i]
                s1 = np.sin(k * (rel @ self.pattern_axes[0]))
                s2 = np.sin(k * (rel @ self.pattern_axes[1]))
                value = self.pattern_colours[i] * (1.0 + self.pattern_contrast * s1 * s2)[:, None]
                out[sel] = np.clip(value, 0.0, 1.0).astype(out.dtype)
        return out

    def specular(self, points: np.ndarray, normals: np.ndarray, center: np.ndarray) -> np.ndarray:
        """:math:`(M,)` highlight seen from the camera at ``center`` (0 where nothing was
        hit or without a specular light)."""
        out = np.zeros(len(points))
        if self.specular_light is None:
            return out
        hit = np.isfinite(points).all(axis=1)
        view = center - points[hit]
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        half = view + self.specular_light
        half /= np.linalg.norm(half, axis=1, keepdims=True)
        n = normals[hit]
        lit = n @ self.specular_light > 0
        cos = np.clip(np.sum(n * half, axis=1), 0.0, None)
        out[hit] = np.where(lit, self.specular_strength * cos**self.specular_shininess, 0.0)
        return out
