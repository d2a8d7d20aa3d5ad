"""Running an exported model with onnxruntime in place of the PyTorch network.

:class:`OnnxRuntimeNetwork` has the part of :class:`~mvskit.network.CascadeMVSNet`'s
interface that :func:`mvskit.inference.run_inference` uses: ``to(device)``, ``eval()``
and ``network(batch) -> MVSOutput``, with the final ``depth`` and ``confidence`` and one
:class:`~mvskit.kernel.records.StageOutput` per stage. So ``mvskit infer --backend
onnxruntime --model OUT.onnx`` writes the same files as the PyTorch backend.

Like the network, it pads inputs whose size is not a multiple of the size multiple
(bottom and right, replicating the border) and crops the outputs back; samples of a batch
run one at a time (the graph's batch size is 1); the view count must be the one the model
was exported for. The graph returns each stage's depth and confidence only, so a stage's
``prob`` and ``hypotheses`` hold the chosen hypothesis alone (``D = 1``: the winning
probability and its depth); ``logits`` and ``cost`` are ``None``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from mvskit.export.graph import INPUTS
from mvskit.export.onnx import read_onnx_metadata
from mvskit.kernel.records import MVSBatch, MVSOutput, StageOutput


class OnnxRuntimeNetwork:
    """An exported model behind the network interface :func:`run_inference` needs.

    Args:
        path: an ONNX file written by :func:`~mvskit.export.export_onnx`.
        threads: onnxruntime's intra-op threads (default: ``torch.get_num_threads()``, so
            that both backends use the same number).
        providers: onnxruntime execution providers (default: CUDA when the device is CUDA
            and the installed onnxruntime has it, else CPU).

    Attributes:
        signature, card, config: the model's metadata (plain data).
        size_multiple, views, num_stages, strides: from the signature.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        threads: int | None = None,
        providers: list[str] | None = None,
    ) -> None:
        meta = read_onnx_metadata(path)
        self.path = Path(path)
        self.signature: dict[str, Any] = meta["signature"]
        self.card: dict[str, Any] = meta["card"]
        self.config: dict[str, Any] = meta["config"]
        self.size_multiple = int(self.signature["size_multiple"])
        self.views = int(self.signature["views"])
        self.num_stages = int(self.signature["num_stages"])
        self.strides = [int(s) for s in self.signature["strides"]]
        self.max_side = int(self.signature["max_side"])
        static = self.signature.get("static_size")
        self.static_size = (int(static[0]), int(static[1])) if static else None
        self.pad_to_multiple = bool(self.config.get("model", {}).get("pad_to_multiple", True))
        self.threads = threads if threads is not None else torch.get_num_threads()
        self._providers = providers
        self.device = torch.device("cpu")
        self.training = False
        self._session: Any = None

    # ---------------------------------------------------------------- the nn.Module part
    def to(self, device: torch.device | str) -> OnnxRuntimeNetwork:
        """Outputs go to ``device``; a CUDA device also selects onnxruntime's CUDA
        provider where it is installed."""
        device = torch.device(device)
        if device != self.device:
            self.device = device
            self._session = None
        return self

    def eval(self) -> OnnxRuntimeNetwork:
        return self

    def set_precision(self, precision: str) -> OnnxRuntimeNetwork:
        """The exported graph computes in float32: ``fp32`` only."""
        if precision != "fp32":
            raise ValueError(
                f"--precision {precision}: the onnxruntime backend runs the exported float32 "
                f"graph (fp32 only)"
            )
        return self

    @property
    def session(self) -> Any:
        if self._session is None:
            # lazy: onnxruntime is needed only to run exported models
            import onnxruntime as ort

            options = ort.SessionOptions()
            options.intra_op_num_threads = self.threads
            options.inter_op_num_threads = 1
            options.log_severity_level = 3  # errors only: not its constant-folding notes
            providers = self._providers
            if providers is None:
                available = ort.get_available_providers()
                cuda = self.device.type == "cuda" and "CUDAExecutionProvider" in available
                providers = ["CUDAExecutionProvider"] if cuda else []
                providers.append("CPUExecutionProvider")
            self._session = ort.InferenceSession(
                str(self.path), sess_options=options, providers=providers
            )
        return self._session

    # ---------------------------------------------------------------- forward
    def __call__(self, batch: MVSBatch) -> MVSOutput:
        return self.forward(batch)

    def forward(self, batch: MVSBatch) -> MVSOutput:
        """Runs every sample of ``batch``; outputs as :class:`MVSOutput` on the device."""
        if batch.num_views != self.views:
            raise ValueError(
                f"{self.path.name} was exported for {self.views} views per sample (the "
                f"reference and {self.views - 1} sources), the batch has {batch.num_views}; "
                f"run with --num-views {self.views} or export with --views {batch.num_views}"
            )
        H, W = batch.image_size
        m = self.size_multiple
        Hp, Wp = H + (-H) % m, W + (-W) % m
        if (Hp, Wp) != (H, W) and not self.pad_to_multiple:
            raise ValueError(
                f"image size {H}x{W} is not a multiple of {m}, which this network needs (the "
                f"exported config has model.pad_to_multiple: false)"
            )
        if self.static_size is not None and (Hp, Wp) != self.static_size:
            h, w = self.static_size
            raise ValueError(
                f"{self.path.name} is a graph of one size, {h}x{w}; the batch is {H}x{W} "
                f"(resize the images, or export a graph of this size)"
            )
        if max(Hp, Wp) > self.max_side:
            raise ValueError(
                f"image size {H}x{W} exceeds the exported model's largest side {self.max_side}"
            )
        samples = [self._run_sample(batch, i, (H, W), (Hp, Wp)) for i in range(batch.batch_size)]
        out = {k: torch.cat([s[k] for s in samples]).to(self.device) for k in samples[0]}
        S = self.num_stages
        stages = []
        for s, stride in enumerate(self.strides):
            h, w = -(-H // stride), -(-W // stride)
            last = s == S - 1
            depth = out["depth"] if last else out[f"depth_stage{s + 1}"]
            confidence = out.get(f"confidence_stage{s + 1}", out["confidence"])
            depth, confidence = depth[..., :h, :w], confidence[..., :h, :w]
            stages.append(
                StageOutput(
                    depth=depth,
                    confidence=confidence,
                    prob=confidence.unsqueeze(1),
                    hypotheses=depth.unsqueeze(1),
                )
            )
        return MVSOutput(
            stages=stages,
            depth=out["depth"][..., :H, :W],
            confidence=out["confidence"][..., :H, :W],
        )

    def _run_sample(
        self, batch: MVSBatch, i: int, size: tuple[int, int], padded: tuple[int, int]
    ) -> dict[str, torch.Tensor]:
        (H, W), (Hp, Wp) = size, padded
        images = batch.images[i : i + 1].float()
        if (Hp, Wp) != (H, W):
            V = images.shape[1]
            flat = F.pad(images.reshape(V, 3, H, W), (0, Wp - W, 0, Hp - H), mode="replicate")
            images = flat.reshape(1, V, 3, Hp, Wp)
        tensors = (
            images,
            batch.intrinsics[i : i + 1].float(),
            batch.cam_from_world[i : i + 1].float(),
            batch.depth_range[i : i + 1].float(),
        )
        feed = {
            name: np.ascontiguousarray(t.detach().cpu().numpy()) for name, t in zip(INPUTS, tensors)
        }
        names = [o.name for o in self.session.get_outputs()]
        results = self.session.run(names, feed)
        return {name: torch.from_numpy(np.asarray(r)) for name, r in zip(names, results)}


def load_onnx_network(
    path: str | Path, device: torch.device | str = "cpu", *, threads: int | None = None
) -> OnnxRuntimeNetwork:
    """The network-like object ``mvskit infer --backend onnxruntime`` runs (a file that is
    not an mvskit ONNX model is a :class:`~mvskit.network.checkpoint.CheckpointError`)."""
    return OnnxRuntimeNetwork(path, threads=threads).to(device)
