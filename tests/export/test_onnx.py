"""ONNX export: the three presets' exported graphs, run with onnxruntime on CPU, reproduce
PyTorch's depths on the parity fixtures (random-weight networks, the fixtures' own sizes
and a second size the graph was not traced at); the runtime adapter writes the same
inference output as the PyTorch network; ``mvskit export`` and ``mvskit info`` on a real
file.

Tolerance (docs/deploy.md): depths within 1e-4 relative of PyTorch's, final confidence
within 1e-4 absolute. The graph computes ``P_src @ inverse(P_ref)`` with a closed-form
inverse in float64 where PyTorch uses LU in float32, and onnxruntime sums convolutions in
its own order, so depths differ in the last bits; the fraction exactly equal is printed,
not asserted. The fixtures' weights are random, their probabilities nearly uniform, so
such rounding can flip a winner-take-all near-tie, which then cascades through the finer
stages: as in the parity tests (``tests/parity``), at most 2 % of the depths may fall
outside the tolerance.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import mvskit
from mvskit.cli import main
from mvskit.export import (
    ExportError,
    ExportRewrites,
    OnnxRuntimeNetwork,
    export_onnx,
    read_onnx_card,
    read_onnx_metadata,
    small_inverse,
)
from mvskit.inference import run_inference
from mvskit.io import read_pfm
from mvskit.kernel.config import dump_config
from mvskit.kernel.records import MVSBatch
from mvskit.network.checkpoint import (
    CheckpointError,
    convert_checkpoint,
    load_checkpoint,
    load_network,
)
from tests.parity.conftest import fixture_dir
from tests.parity.official import batch_from_official

DEPTH_RTOL = 1e-4
CONFIDENCE_ATOL = 1e-4
#: Near-ties of random weights (see the module docstring and tests/parity).
RELAXED_FRACTION = 0.02

#: preset fixture folder -> converter
FIXTURES = {
    "icg_mvsnet": "icg-official",
    "mvster": "mvster-official",
    "geomvsnet": "geomvsnet-official",
}


class Exported:
    """A converted fixture checkpoint, its network, its input and its ONNX export."""

    def __init__(self, name: str, tmp: Path) -> None:
        folder = fixture_dir(name)
        inputs = torch.load(folder / "inputs.pt", map_location="cpu", weights_only=True)
        self.batch = batch_from_official(inputs)
        self.checkpoint, _ = convert_checkpoint(
            FIXTURES[name], folder / "checkpoint.pth", tmp / f"{name}.safetensors"
        )
        self.network = load_network(self.checkpoint)
        self.onnx = tmp / f"{name}.onnx"
        self.dynamic = True
        if name == "icg_mvsnet":  # through the command line
            V = self.batch.num_views
            code = main(["export", str(self.checkpoint), str(self.onnx), "--views", str(V)])
            assert code == 0
        else:
            # GeoMVSNet's frequency filter computes its cut-off with Python numbers from the
            # map size: its graph is one of the fixture's size (docs/deploy.md)
            self.dynamic = name != "geomvsnet"
            export_onnx(
                self.network,
                self.onnx,
                views=self.batch.num_views,
                example_size=None if self.dynamic else self.batch.image_size,
                dynamic=self.dynamic,
                card=load_checkpoint(self.checkpoint)["card"],
            )
        self.runtime = OnnxRuntimeNetwork(self.onnx)


@pytest.fixture(
    scope="module",
    # one worker per preset (scripts/test.sh runs pytest-xdist with --dist loadgroup):
    # every worker that ran a preset's tests would export that preset again
    params=[pytest.param(name, marks=pytest.mark.xdist_group(f"onnx-{name}")) for name in FIXTURES],
)
def exported(request, tmp_path_factory) -> Exported:
    return Exported(request.param, tmp_path_factory.mktemp(request.param))


def _resized(batch: MVSBatch, size: tuple[int, int]) -> MVSBatch:
    B, V, _, H, W = batch.images.shape
    images = F.interpolate(batch.images.flatten(0, 1), size=size, mode="bilinear")
    K = batch.intrinsics.clone()
    K[..., 0, :] *= size[1] / W
    K[..., 1, :] *= size[0] / H
    return MVSBatch(
        images=images.unflatten(0, (B, V)),
        intrinsics=K,
        cam_from_world=batch.cam_from_world,
        depth_range=batch.depth_range,
    )


def _within(a: torch.Tensor, b: torch.Tensor, rtol: float) -> float:
    x, y = a.double().numpy(), b.double().numpy()
    return float((np.abs(x - y) <= rtol * np.abs(y)).mean())


def _compare(exported: Exported, batch: MVSBatch, label: str) -> None:
    with torch.inference_mode():
        ref = exported.network(batch)
    got = exported.runtime(batch)
    assert got.depth.shape == ref.depth.shape and got.confidence.shape == ref.confidence.shape
    d, r = got.depth.double().numpy(), ref.depth.double().numpy()
    rel = np.abs(d - r) / np.abs(r)
    conf = np.abs(got.confidence.double().numpy() - ref.confidence.double().numpy())
    within = _within(got.depth, ref.depth, DEPTH_RTOL)
    conf_within = float((conf <= CONFIDENCE_ATOL).mean())
    print(
        f"{label}: depth {100 * (d == r).mean():.1f} % equal, {100 * within:.2f} % within "
        f"{DEPTH_RTOL:g} relative (max {rel.max():.2g}); confidence {100 * conf_within:.2f} % "
        f"within {CONFIDENCE_ATOL:g} (max |difference| {conf.max():.2g})"
    )
    assert within >= 1 - RELAXED_FRACTION, label
    assert conf_within >= 1 - RELAXED_FRACTION, label
    for s, (a, b) in enumerate(zip(got.stages, ref.stages)):
        assert a.depth.shape == b.depth.shape and a.confidence.shape == b.confidence.shape
        assert _within(a.depth, b.depth, DEPTH_RTOL) >= 1 - RELAXED_FRACTION, (label, s)


def test_fixture_depths_match_pytorch(exported: Exported) -> None:
    _compare(exported, exported.batch, f"{exported.onnx.stem} at the fixture size")


def test_other_sizes_run_through_the_same_graph(exported: Exported) -> None:
    """The height and width are dynamic: another multiple of the size multiple runs as
    is, any other size is padded by the adapter as the network pads it."""
    H, W = exported.batch.image_size
    m = exported.runtime.size_multiple
    transposed = _resized(exported.batch, (W // m * m, H // m * m))
    if not exported.dynamic:
        with pytest.raises(ValueError, match=f"a graph of one size, {H}x{W}"):
            exported.runtime(transposed)
        return
    _compare(exported, transposed, "transposed size")
    _compare(exported, _resized(exported.batch, (H - 9, W + 13)), "padded size")


def test_metadata_signature_and_card(exported: Exported) -> None:
    meta = read_onnx_metadata(exported.onnx)
    sig = meta["signature"]
    assert sig["views"] == exported.batch.num_views and sig["opset"] >= 16
    assert sig["size_multiple"] == exported.network.size_multiple
    assert list(sig["inputs"]) == ["images", "intrinsics", "cam_from_world", "depth_range"]
    assert list(sig["outputs"])[:2] == ["depth", "confidence"]
    card = read_onnx_card(exported.onnx)
    assert card["origin"]["kind"] == "converted" and card["origin"]["exported"]["format"] == "onnx"
    assert card["weights"]["tensors"] == len(exported.network.state_dict())
    assert meta["config"]["model"] == dump_config(exported.network.config)["model"]
    import onnx

    model = onnx.load(str(exported.onnx))
    onnx.checker.check_model(model)
    inputs = {i.name: i for i in model.graph.input}
    dims = inputs["images"].type.tensor_type.shape.dim
    assert [d.dim_value for d in dims[:3]] == [1, exported.batch.num_views, 3]
    if exported.dynamic:  # height and width are symbolic
        assert dims[3].dim_param and dims[4].dim_param and sig["static_size"] is None
    else:
        assert (
            [d.dim_value for d in dims[3:]] == sig["static_size"] == list(exported.batch.image_size)
        )


def test_infer_output_layout_is_the_same(exported: Exported, tmp_path: Path) -> None:
    if exported.onnx.stem != "icg_mvsnet":
        pytest.skip("one network is enough for the output layout")
    batch = MVSBatch(
        images=exported.batch.images,
        intrinsics=exported.batch.intrinsics,
        cam_from_world=exported.batch.cam_from_world,
        depth_range=exported.batch.depth_range,
        meta={"scan": ["scan1"], "view_ids": [list(range(exported.batch.num_views))]},
    )
    for confidence in ("last", "product"):
        a = run_inference(
            exported.network,
            [batch],
            tmp_path / f"torch_{confidence}",
            progress=False,
            confidence=confidence,
        )
        b = run_inference(
            exported.runtime,  # type: ignore[arg-type]  # it quacks like the network
            [batch],
            tmp_path / f"onnx_{confidence}",
            progress=False,
            confidence=confidence,
        )
        files_a = sorted(p.relative_to(a.out) for p in a.out.rglob("*") if p.is_file())
        files_b = sorted(p.relative_to(b.out) for p in b.out.rglob("*") if p.is_file())
        assert files_a == files_b and files_a
        for rel in files_a:
            if rel.suffix == ".pfm":
                x, y = read_pfm(a.out / rel), read_pfm(b.out / rel)
                assert x.shape == y.shape
                close = np.abs(y - x) <= CONFIDENCE_ATOL + DEPTH_RTOL * np.abs(x)
                assert close.mean() >= 1 - RELAXED_FRACTION, rel
            elif rel.suffix == ".txt":
                assert (a.out / rel).read_text() == (b.out / rel).read_text()


def test_info_prints_the_exported_card(exported: Exported, capsys) -> None:
    if exported.onnx.stem != "icg_mvsnet":
        pytest.skip("one file is enough for the command")
    assert main(["info", str(exported.onnx)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^file +.*icg_mvsnet.onnx \(onnx", out, re.M)
    assert re.search(r"^origin +converted$", out, re.M) and "exported" in out


def test_view_count_is_fixed_at_export(exported: Exported) -> None:
    b = exported.batch
    fewer = MVSBatch(b.images[:, :3], b.intrinsics[:, :3], b.cam_from_world[:, :3], b.depth_range)
    with pytest.raises(ValueError, match=f"exported for {b.num_views} views"):
        exported.runtime(fewer)
    assert exported.runtime.set_precision("fp32") is exported.runtime
    with pytest.raises(ValueError, match="fp32 only"):
        exported.runtime.set_precision("bf16")


def test_small_inverse_matches_linalg() -> None:
    g = torch.Generator().manual_seed(0)
    for n in (2, 3, 4):
        A = torch.randn(6, n, n, generator=g, dtype=torch.float64) + 3 * torch.eye(n)
        torch.testing.assert_close(small_inverse(A), torch.linalg.inv(A), rtol=1e-12, atol=1e-12)
    P = torch.randn(2, 4, 4, generator=g) + 4 * torch.eye(4)
    with ExportRewrites():
        traced = torch.inverse(P)
    torch.testing.assert_close(traced, small_inverse(P), rtol=0, atol=0)
    with pytest.raises(ValueError, match="up to 4x4"):
        small_inverse(torch.eye(5))


def test_bad_requests_and_files(tmp_path: Path) -> None:
    net = mvskit.build_network("icg_mvsnet")
    with pytest.raises(ExportError, match="opset 15"):
        export_onnx(net, tmp_path / "x.onnx", opset=15)
    with pytest.raises(ExportError, match="not a multiple of 64"):
        export_onnx(net, tmp_path / "x.onnx", example_size=(100, 128))
    assert not (tmp_path / "x.onnx").exists()
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(CheckpointError, match="junk.onnx is not an ONNX model"):
        OnnxRuntimeNetwork(junk)
    import onnx

    onnx.save(onnx.helper.make_model(onnx.helper.make_graph([], "g", [], [])), tmp_path / "o.onnx")
    with pytest.raises(CheckpointError, match="not one exported by mvskit"):
        OnnxRuntimeNetwork(tmp_path / "o.onnx")


def test_infer_command_with_the_onnxruntime_backend(exported: Exported, tmp_path: Path) -> None:
    """``mvskit infer --backend onnxruntime --model`` writes what ``mvskit infer CKPT``
    writes, on a rendered scene of the view count the graph was exported for."""
    if exported.onnx.stem != "icg_mvsnet":
        pytest.skip("one network is enough for the command")
    from mvskit.synth import generate

    V = exported.batch.num_views
    data = tmp_path / "synth"
    generate(data, scenes=1, views=V, size=(64, 128), lights=1, progress=False)
    common = ["--data", str(data / "mvs"), "--num-views", str(V), "--num-workers", "0"]
    common += ["--no-progress", "--no-previews"]
    torch_out, onnx_out = tmp_path / "torch", tmp_path / "onnx"
    assert main(["infer", str(exported.checkpoint), "--out", str(torch_out), *common]) == 0
    args = ["infer", "--backend", "onnxruntime", "--model", str(exported.onnx)]
    assert main([*args, "--out", str(onnx_out), *common]) == 0
    files = sorted(p.relative_to(torch_out) for p in torch_out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(onnx_out) for p in onnx_out.rglob("*") if p.is_file())
    for rel in files:
        if "depth_est" in rel.parts:
            x, y = read_pfm(torch_out / rel), read_pfm(onnx_out / rel)
            assert (np.abs(y - x) <= DEPTH_RTOL * np.abs(x)).mean() >= 1 - RELAXED_FRACTION
    assert main([*args, "--out", str(tmp_path / "x"), *common, "--precision", "bf16"]) == 2
    assert main(["infer", "--out", str(tmp_path / "y"), *common]) == 2
