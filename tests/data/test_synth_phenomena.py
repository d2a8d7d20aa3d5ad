"""Synthetic phenomena: each mask means what it says, and the ground truth stays exact."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mvskit.cli import main
from mvskit.evaluation import PHENOMENA, read_phenomenon_masks
from mvskit.io import read_image, read_mask, read_pfm
from mvskit.synth import SynthDataset, generate
from tests.data.test_synth import official_cam, project, sample_inverse_depth

SIZE = (48, 64)
VIEWS = 4
NO_EXPOSURE = "textureless,repetitive,occlusion,thin,specular"
LAMBERTIAN = "textureless,repetitive,occlusion,thin"


@pytest.fixture(scope="module")
def sets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, SynthDataset]:
    """One scene seen by 4 views, with every phenomenon and with some left out."""
    root = tmp_path_factory.mktemp("phenomena")
    out = {}
    for key, spec in (("all", "all"), ("no_exposure", NO_EXPOSURE), ("lambertian", LAMBERTIAN)):
        out[key] = generate(
            root / key, scenes=1, views=VIEWS, size=SIZE, seed=5, lights=1,
            phenomena=spec, progress=False,
        )  # fmt: skip
    return out


def _scan(data: SynthDataset) -> Path:
    return data.mvs / data.scans[0]


def _info(data: SynthDataset) -> dict:
    return json.loads((data.root / "synth.json").read_text())


def _grey(path: Path) -> np.ndarray:
    return read_image(path).astype(np.float64).mean(axis=2)


def test_layout_metadata_and_resolution(sets: dict[str, SynthDataset]) -> None:
    data = sets["all"]
    info = _info(data)
    assert info["phenomena"]["names"] == list(PHENOMENA)
    assert info["phenomena"]["settings"]["thin_rods"] == 4
    scan_info = info["scans"][data.scans[0]]["phenomena"]
    H, W = SIZE
    for v in range(VIEWS):
        masks = read_phenomenon_masks(_scan(data), v)
        assert list(masks) == list(PHENOMENA)
        depth = read_pfm(_scan(data) / "depths" / f"{v:08d}.pfm")
        raw_dir = data.dtu / "Depths_raw" / data.scans[0]
        raw = read_phenomenon_masks(raw_dir, v)
        for name, m in masks.items():
            assert m.dtype == bool and m.shape == (H, W)
            assert not (m & (depth <= 0)).any()
            assert int(m.sum()) == scan_info["mask_pixels"][name][v]
            assert raw[name].shape == (2 * H, 2 * W)
            if name != "occlusion":  # a per-ray property: the raw mask's even pixels
                assert (raw[name][::2, ::2] == m).all(), (name, v)
        assert (masks["exposure"] == (depth > 0)).all()
    ref = read_phenomenon_masks(_scan(data), 0)
    assert all(ref[p].sum() >= 20 for p in PHENOMENA), {p: int(ref[p].sum()) for p in ref}


def test_ground_truth_stays_exact(sets: dict[str, SynthDataset]) -> None:
    scan = _scan(sets["all"])
    for i in range(VIEWS):
        for j in range(VIEWS):
            if i == j:
                continue
            u, v, z, di, _ = project(scan, i, j)
            dj = read_pfm(scan / "depths" / f"{j:08d}.pfm").astype(np.float64)
            sampled, ok = sample_inverse_depth(dj, u, v)
            rel = np.abs(sampled - z) / z
            visible = ok & (rel < 1e-2) & (di.ravel() > 0)
            assert visible.mean() > 0.4, (i, j, visible.mean())
            # interpolating 1/depth is exact inside planar faces only: rods, occluders and
            # sphere facets leave fewer such pixels than the plain scenes, hence a quantile
            assert np.quantile(rel[visible], 0.3) < 1e-6, (i, j, np.quantile(rel[visible], 0.3))
    # the appearance phenomena leave the geometry alone: same depth files, same rods
    for v in range(VIEWS):
        a = (scan / "depths" / f"{v:08d}.pfm").read_bytes()
        b = (_scan(sets["lambertian"]) / "depths" / f"{v:08d}.pfm").read_bytes()
        assert a == b


def test_appearance_only_phenomena_keep_the_depth(tmp_path: Path) -> None:
    kw = dict(scenes=1, views=3, size=(24, 32), seed=2, lights=1, progress=False)
    plain = generate(tmp_path / "plain", **kw)  # type: ignore[arg-type]
    looks = generate(
        tmp_path / "looks",
        phenomena=("textureless", "repetitive", "specular", "exposure"),
        **kw,  # type: ignore[arg-type]
    )
    for v in range(3):
        name = f"{v:08d}.pfm"
        assert (_scan(plain) / "depths" / name).read_bytes() == (
            _scan(looks) / "depths" / name
        ).read_bytes()
    assert read_phenomenon_masks(_scan(plain), 0) == {}
    assert "phenomena" not in _info(plain)
    image = "images/00000000.png"
    assert (_scan(plain) / image).read_bytes() != (_scan(looks) / image).read_bytes()


def test_textureless_regions_have_no_image_gradient(sets: dict[str, SynthDataset]) -> None:
    scan = _scan(sets["lambertian"])
    for v in range(VIEWS):
        grey = _grey(scan / "images" / f"{v:08d}.png")
        mask = read_mask(scan / "masks" / "textureless" / f"{v:08d}.png")
        gx = np.abs(grey[1:-1, 2:] - grey[1:-1, :-2]) / 2
        gy = np.abs(grey[2:, 1:-1] - grey[:-2, 1:-1]) / 2
        grad = np.hypot(gx, gy)
        inner = np.ones_like(mask[1:-1, 1:-1])
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                inner &= mask[1 + dy : mask.shape[0] - 1 + dy, 1 + dx : mask.shape[1] - 1 + dx]
        depth = read_pfm(scan / "depths" / f"{v:08d}.pfm")[1:-1, 1:-1]
        textured = ~mask[1:-1, 1:-1] & (depth > 0)
        textured &= ~read_mask(scan / "masks" / "repetitive" / f"{v:08d}.png")[1:-1, 1:-1]
        assert inner.sum() > 30
        assert np.median(grad[inner]) < 0.6, np.median(grad[inner])
        assert np.median(grad[textured]) > 4 * max(np.median(grad[inner]), 0.5)


def _autocorrelation(grey: np.ndarray, mask: np.ndarray, lags: range) -> np.ndarray:
    """Correlation of pixel pairs (x, x + lag) of a row, both in the mask."""
    out = []
    for lag in lags:
        both = mask[:, :-lag] & mask[:, lag:]
        a, b = grey[:, :-lag][both], grey[:, lag:][both]
        out.append(np.corrcoef(a, b)[0, 1])
    return np.array(out)


def test_repetitive_regions_are_periodic(sets: dict[str, SynthDataset]) -> None:
    data = sets["lambertian"]
    scan = _scan(data)
    period = _info(data)["phenomena"]["settings"]["repetitive_period"] * SIZE[1]
    lags = range(1, 13)
    grey = _grey(scan / "images" / "00000000.png")
    mask = read_mask(scan / "masks" / "repetitive" / "00000000.png")
    ac = _autocorrelation(grey, mask, lags)
    trough = int(np.argmin(ac))
    peak = trough + int(np.argmax(ac[trough:]))
    assert ac[trough] < -0.3 and ac[peak] > 0.4, ac.round(2)
    assert abs(lags[peak] - period) <= 0.35 * period, (lags[peak], period)
    # ordinary texture is not periodic like this
    other = ~mask & ~read_mask(scan / "masks" / "textureless" / "00000000.png")
    other &= read_pfm(scan / "depths" / "00000000.pfm") > 0
    ac_other = _autocorrelation(grey, other, lags)
    assert ac_other.min() > -0.3 or ac_other[int(np.argmin(ac_other)) :].max() < 0.4


def test_occlusion_pixels_are_next_to_discontinuities_or_hidden(
    sets: dict[str, SynthDataset],
) -> None:
    data = sets["all"]
    scan = _scan(data)
    band = _info(data)["phenomena"]["settings"]["occlusion_band"]
    depth = read_pfm(scan / "depths" / "00000000.pfm").astype(np.float64)
    mask = read_mask(scan / "masks" / "occlusion" / "00000000.png")
    H, W = depth.shape
    # a depth step > 2 % between 4-neighbours (or a neighbour without a surface)
    jump = np.zeros((H, W), bool)
    big = np.zeros((H, W), bool)
    for a, b in (
        ((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
        ((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
    ):
        da, db = depth[a], depth[b]
        near = np.minimum(np.where(da > 0, da, np.inf), np.where(db > 0, db, np.inf))
        step = np.abs(da - db) > 0.02 * near
        jump[a] |= step
        jump[b] |= step
        clear = (da > 0) & (db > 0) & (np.abs(da - db) > 0.1 * near)
        big[a] |= clear
        big[b] |= clear
    near_jump = np.zeros((H, W), bool)
    padded = np.pad(jump, band)
    for dy in range(-band, band + 1):
        for dx in range(-band, band + 1):
            near_jump |= padded[band + dy : band + dy + H, band + dx : band + dx + W]
    hidden = np.zeros(H * W, bool)
    for j in range(1, VIEWS):
        u, v, z, _, _ = project(scan, 0, j)
        dj = read_pfm(scan / "depths" / f"{j:08d}.pfm").astype(np.float64)
        ui, vi = np.round(u), np.round(v)
        inside = (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H) & (depth.ravel() > 0)
        d = np.zeros(H * W)
        d[inside] = dj[vi[inside].astype(int), ui[inside].astype(int)]
        hidden |= inside & (d > 0) & (d < 0.98 * z)
    hidden = hidden.reshape(H, W)
    explained = near_jump | hidden
    assert mask.sum() > 50 and hidden.sum() > 10
    assert explained[mask].mean() > 0.99, explained[mask].mean()
    assert mask[big].mean() > 0.95, mask[big].mean()
    assert mask[hidden].mean() > 0.95, mask[hidden].mean()
    assert mask.mean() < 0.8  # a region, not the whole image


def test_thin_pixels_are_on_the_rods(sets: dict[str, SynthDataset]) -> None:
    data = sets["all"]
    scan = _scan(data)
    rods = _info(data)["scans"][data.scans[0]]["phenomena"]["thin_rods"]
    assert len(rods) >= 2
    K, E, _ = official_cam(scan / "cams" / "00000000_cam.txt")
    centre = -E[:3, :3].T @ E[:3, 3]
    for rod in rods:  # thin: about thin_width (1.5) pixels across at the rod's distance
        p, d = np.array(rod["point"]), np.array(rod["direction"])
        distance = np.linalg.norm(np.cross(centre - p, d))
        assert 2 * rod["radius"] * K[0, 0] / distance < 2.0
    *_, world = project(scan, 0, 1)
    mask = read_mask(scan / "masks" / "thin" / "00000000.png").ravel()
    pts = world[:, mask].T
    dist = np.full(len(pts), np.inf)
    ratio = np.full(len(pts), np.inf)
    for rod in rods:
        p, d = np.array(rod["point"]), np.array(rod["direction"])
        off = pts - p
        r = np.linalg.norm(off - np.outer(off @ d, d), axis=1)
        better = np.abs(r - rod["radius"]) < dist
        dist[better] = np.abs(r - rod["radius"])[better]
        ratio[better] = (r / rod["radius"])[better]
    assert mask.sum() > 20
    # on a rod's surface: between the 16-gon's inner radius and its circumradius
    assert (ratio > 0.97).all() and (ratio < 1.0 + 1e-3).all(), (ratio.min(), ratio.max())


def test_specular_highlights_break_the_lambertian_model(sets: dict[str, SynthDataset]) -> None:
    glossy, matte = _scan(sets["no_exposure"]), _scan(sets["lambertian"])
    mask = read_mask(glossy / "masks" / "specular" / "00000000.png").ravel()
    h0 = _grey(glossy / "images" / "00000000.png") - _grey(matte / "images" / "00000000.png")
    h0 = h0.ravel()
    assert mask.sum() > 20 and np.median(h0[mask]) > 10  # the highlight adds light
    H, W = SIZE
    changed = []
    for j in range(1, VIEWS):
        u, v, z, di, _ = project(glossy, 0, j)
        dj = read_pfm(glossy / "depths" / f"{j:08d}.pfm").astype(np.float64)
        ui, vi = np.round(u).astype(int), np.round(v).astype(int)
        inside = (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H) & (di.ravel() > 0)
        ui, vi = np.clip(ui, 0, W - 1), np.clip(vi, 0, H - 1)
        seen = inside & (np.abs(dj[vi, ui] - z) < 0.005 * z) & mask
        gj = _grey(glossy / "images" / f"{j:08d}.png")[vi, ui]
        mj = _grey(matte / "images" / f"{j:08d}.png")[vi, ui]
        m0 = _grey(matte / "images" / "00000000.png").ravel()
        lambertian = np.abs(m0 - mj)[seen]  # the same point under the Lambertian model
        glossy_diff = np.abs(h0 - (gj - mj))[seen]  # the highlight's change between views
        if seen.sum() > 10:
            changed.append(np.median(glossy_diff) > 3 * max(np.median(lambertian), 1.0))
    assert changed and all(changed)


def test_exposure_gain_is_recorded_and_applied(sets: dict[str, SynthDataset]) -> None:
    data = sets["all"]
    exposure = _info(data)["scans"][data.scans[0]]["phenomena"]["exposure"]
    factor = np.array(exposure["factor"])
    assert factor.shape == (VIEWS, 3)
    assert np.allclose(factor, np.array(exposure["gain"])[:, None] * exposure["white_balance"])
    assert factor.mean(axis=1).max() / factor.mean(axis=1).min() > 1.05
    for v in range(VIEWS):
        a = read_image(_scan(data) / "images" / f"{v:08d}.png").astype(np.float64)
        b = read_image(_scan(sets["no_exposure"]) / "images" / f"{v:08d}.png").astype(np.float64)
        for c in range(3):
            ok = (b[..., c] > 40) & (a[..., c] < 250)
            ratio = np.median(a[..., c][ok] / b[..., c][ok])
            assert ratio == pytest.approx(factor[v, c], rel=0.02), (v, c)


def test_cli_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    assert main(["synth", str(out), "--phenomena", "thin,glare", "--quiet"]) == 2
    assert "glare" in capsys.readouterr().err and not out.exists()
    assert main(["synth", str(out), "--phenomena-settings", "thin_rods=2", "--quiet"]) == 2
    assert "needs --phenomena" in capsys.readouterr().err
    args = ["synth", str(out), "--scenes", "1", "--views", "2", "--size", "16x24", "--quiet"]
    assert main([*args, "--phenomena", "thin", "--phenomena-settings", "thin_rods=two"]) == 2
    assert "thin_rods" in capsys.readouterr().err
    assert main([*args, "--phenomena", "thin,exposure", "--phenomena-settings", "thin_rods=1"]) == 0
    info = json.loads((out / "synth.json").read_text())
    assert info["phenomena"]["names"] == ["thin", "exposure"]
    assert info["phenomena"]["settings"]["thin_rods"] == 1
    assert sorted(p.name for p in (out / "mvs" / "scan1" / "masks").iterdir() if p.is_dir()) == [
        "exposure",
        "thin",
    ]
