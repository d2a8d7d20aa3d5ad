"""The dataset adapters read each fixture's ``loader_input/`` into the tensors the official
test loader made from it (``inputs.pt``).

Everything but the fixture root comes from the files: the layout from the folder, the batch
size and view count from ``imgs``, the depth rule and plane count from ``depth_values``
(192 values: the float32 ``arange``; 2 values: GeoMVSNet's ``[min, min + 191.5 interval]``),
the interval scale from those values and the reference camera file, the stage strides from
the per-stage intrinsics, and the resize limits from ``rig.json`` / ``fixture_meta.json``
when they hold loader settings (otherwise the official loader's defaults).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from mvskit.data import Resize, build_dataset, collate, detect_kind
from mvskit.data.depth import depth_interval
from mvskit.geometry.camera import scale_intrinsics
from mvskit.io import read_cam
from tests.parity.conftest import fixture_dir, reference_root

KNOWN = ["icg_mvsnet", "icg_mvsnet_trained", "mvster", "geomvsnet"]
#: the official loaders' default size limits (H, W) when a fixture records none
DEFAULT_MAX = {"mvsnet": (864, 1152), "dtu_test": (1200, 1600)}
#: interval scales the official scripts pass; a scale derived from a fixture must be one of
#: them, or the derivation would absorb a wrong interval rule and the test could not fail
OFFICIAL_INTERVAL_SCALES = (1.0, 1.06)


def _names() -> list[str]:
    root = reference_root()
    found = sorted(p.parent.name for p in root.glob("*/loader_input")) if root.is_dir() else []
    return KNOWN + [n for n in found if n not in KNOWN]


def _loader_settings(folder: Path) -> dict:
    for name in ("rig.json", "fixture_meta.json"):
        path = folder / name
        if path.is_file():
            data = json.loads(path.read_text())
            if isinstance(data.get("loader"), dict):
                return data["loader"]
    return {}


def _derive_interval_scale(dataset_kind: str, inputs: dict, cam_path: Path) -> float:
    values = inputs["depth_values"][0].double()
    cam = read_cam(cam_path)
    if values.numel() == 2:
        span, steps, planes = values[1] - values[0], 192 - 0.5, 192
    else:
        span, steps, planes = values[-1] - values[0], values.numel() - 1, values.numel()
    estimate = float(span) / steps / depth_interval(cam, planes, 1.0)
    return round(estimate, 4)


def _stride(final: torch.Tensor, stage: torch.Tensor) -> int:
    ratio = float(final[0, 0, 0, 0] / stage[0, 0, 0, 0])
    stride = round(ratio)
    assert stride >= 1 and 2 ** round(math.log2(stride)) == stride, ratio
    return stride


@pytest.mark.parametrize("name", _names())
def test_loader_reproduces_official_inputs(name: str) -> None:
    folder = fixture_dir(name)
    source = folder / "loader_input"
    if not (source.is_dir() and (folder / "inputs.pt").is_file()):
        pytest.skip(f"{folder} has no loader_input/ and inputs.pt")
    inputs = torch.load(folder / "inputs.pt", weights_only=True)
    B, V = inputs["imgs"].shape[:2]
    kind = detect_kind(source)
    assert kind in ("mvsnet", "dtu_test"), f"unrecognised layout in {source}"
    settings = _loader_settings(folder)
    max_h = int(settings.get("max_h", DEFAULT_MAX[kind][0]))
    max_w = int(settings.get("max_w", DEFAULT_MAX[kind][1]))
    scans = source / "list.txt" if (source / "list.txt").is_file() else None
    probe = build_dataset(kind, source, scans=scans, num_views=V)
    cam_path = probe.view_files(
        probe.entries[0].scan, probe.entries[0].pair.ref, probe.entries[0].light
    ).cam
    interval_scale = float(
        settings.get("interval_scale") or _derive_interval_scale(kind, inputs, cam_path)
    )
    assert interval_scale in OFFICIAL_INTERVAL_SCALES, (
        f"{name}: the depth values imply an interval scale of {interval_scale}, not one the "
        f"official scripts use {OFFICIAL_INTERVAL_SCALES}: the interval rule is off"
    )
    num_values = inputs["depth_values"].shape[1]
    dataset = build_dataset(
        kind,
        source,
        scans=scans,
        num_views=V,
        resize=Resize.official(max_h, max_w),
        interval_scale=interval_scale,
        depth_end="half" if num_values == 2 else "arange",
        num_depth=192 if num_values == 2 else num_values,
    )
    assert len(dataset) >= B
    batch = collate([dataset[i] for i in range(B)])

    assert batch.images.shape == inputs["imgs"].shape
    torch.testing.assert_close(batch.images, inputs["imgs"], rtol=0, atol=1e-6)

    proj = inputs["proj_matrices"]
    keys = sorted(proj, key=lambda k: int(k.removeprefix("stage")))
    final = proj[keys[-1]][:, :, 1, :3, :3]
    for key in keys:
        stride = _stride(final, proj[key][:, :, 1, :3, :3])
        K = scale_intrinsics(batch.intrinsics, 1.0 / stride)
        torch.testing.assert_close(
            K, proj[key][:, :, 1, :3, :3], rtol=1e-6, atol=1e-6, msg=f"{key} intrinsics"
        )
        torch.testing.assert_close(
            batch.cam_from_world, proj[key][:, :, 0], rtol=1e-6, atol=1e-6, msg=f"{key} extrinsics"
        )

    values = inputs["depth_values"]
    assert torch.equal(batch.depth_range[:, 0], values[:, 0])
    assert torch.equal(batch.depth_range[:, 1], values[:, -1])  # exactly the last value
    if num_values > 2:
        assert torch.equal(batch.meta["depth_values"], values)
