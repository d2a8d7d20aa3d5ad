"""Cascade network assembled from a config.

Assembly builds the feature extractor, reads its declared per-stage channels and strides,
and then, stage by stage, the sampler (which declares D), the aggregator (given the
feature channels, D and what the previous aggregator shares) and the regularizer (given
the aggregator's declared output channels). Context requirements (``requires``) are checked
against what the previous stage provides before any forward pass, so incompatible
combinations fail at assembly with both components named.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import fields, replace
from typing import Any, Literal, cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.profiler import record_function
from torch.utils.checkpoint import checkpoint

from mvskit.geometry.camera import scale_intrinsics
from mvskit.geometry.heads import HEADS, upsample_confidence
from mvskit.geometry.warping import plane_sweep
from mvskit.kernel.config import Config, ModelConfig, load_config
from mvskit.kernel.config.choice import ComponentChoice
from mvskit.kernel.interfaces import CostAggregator, DepthSampler, FeatureExtractor, Regularizer
from mvskit.kernel.interfaces.component import (
    ALWAYS_PROVIDED,
    PREVIOUS_COST,
    Component,
    ContextKey,
)
from mvskit.kernel.records import (
    AggregatorSpec,
    MVSBatch,
    MVSOutput,
    RegularizerSpec,
    SharedModules,
    StageContext,
    StageOutput,
    StageSpec,
)
from mvskit.kernel.registry import Registry, get_registry
from mvskit.kernel.slots import slot as slot_named
from mvskit.utils import heap


def _release_heap(device: torch.device) -> None:
    """Without autograd on the CPU, hands the C heap's free memory back to the system
    (:mod:`mvskit.utils.heap`) before a stage's aggregation and regularizer: freed
    volumes of earlier steps would otherwise stay resident under the next step's
    temporaries."""
    if device.type == "cpu" and not torch.is_grad_enabled():
        heap.release()


class AssemblyError(ValueError):
    """Components of a config do not fit together."""


Precision = Literal["fp32", "bf16", "fp16"]

#: The parts of a training forward that :meth:`CascadeMVSNet.set_gradient_checkpointing`
#: can recompute in the backward instead of keeping their activations.
CHECKPOINT_PARTS = ("features", "regularizers")

#: The compute types of :attr:`CascadeMVSNet.precision` (``None``: no autocast).
PRECISIONS: dict[str, torch.dtype | None] = {
    "fp32": None,
    "bf16": torch.bfloat16,
    "fp16": torch.float16,
}


class CascadeMVSNet(nn.Module):
    """A cascade MVS network: one feature extractor, per-stage sampler, aggregator and
    regularizer, and a depth head.

    ``forward(batch)`` returns :class:`~mvskit.kernel.records.MVSOutput`. :meth:`forward_stage`
    runs a single stage, optionally on given hypotheses.

    Attributes:
        config: the resolved :class:`~mvskit.kernel.config.Config` the network was built from.
        size_multiple: input sizes the components accept without padding.
        precision: ``"fp32"`` (default), ``"bf16"`` or ``"fp16"``: the compute type of the
            feature extractor, the aggregators and the regularizers (``torch.autocast``).
            Hypotheses, the plane-sweep geometry and its sampling, the softmax and the
            depth head always run in float32 (also under an enclosing autocast, as in
            AMP training); weights stay float32. See
            ``docs/inference.md`` for what it does to speed and depth.
        gradient_checkpointing: the parts of a training forward (``features``: each call
            of the feature extractor; ``regularizers``: each stage's regularizer) whose
            activations are recomputed in the backward instead of kept
            (:meth:`set_gradient_checkpointing`); empty by default.

    Every part of a forward runs inside a ``torch.profiler.record_function`` scope named
    ``features``, ``stage<s>.<part>`` with ``part`` one of ``sample``, ``warp``,
    ``aggregate``, ``regularize``, ``head``: ``mvskit bench --profile`` reads them.
    """

    precision: Precision = "fp32"
    gradient_checkpointing: frozenset[str] = frozenset()

    def __init__(self, config: Config | ModelConfig, *, registry: Registry | None = None):
        super().__init__()
        registry = registry or get_registry()
        if isinstance(config, ModelConfig):
            config = Config(model=config)
        self.config = config
        model = config.model
        S = model.num_stages
        self.num_stages = S
        self.head_name = model.head
        self.head = HEADS[model.head]

        self.feature: FeatureExtractor = _build(
            registry, model.feature, "feature", None, lambda cls, cfg: cls(cfg, S)
        )
        infos = self.feature.feature_info
        if len(infos) != S:
            raise AssemblyError(
                f"model.feature ({model.feature.name}) produces {len(infos)} "
                f"stages but model.num_stages is {S}"
            )
        self.shared = SharedModules()
        samplers: list[DepthSampler] = []
        aggregators: list[CostAggregator] = []
        regularizers: list[Regularizer] = []
        previous: RegularizerSpec | None = None
        provides: frozenset[str] = frozenset()
        owners: dict[str, str] = {}
        for s in range(S):
            spec = StageSpec(
                index=s,
                num_stages=S,
                stride=infos[s].stride,
                feature_channels=infos[s].channels,
                previous=previous,
            )
            sampler: DepthSampler = _build(
                registry, model.sampler, "sampler", s, lambda cls, cfg, sp=spec: cls(cfg, sp)
            )
            self._adopt_shared(sampler)
            agg_spec = AggregatorSpec(
                **_fields(spec),
                num_hypotheses=sampler.num_hypotheses,
                previous_cost=aggregators[-1].cost_spec if aggregators else None,
            )
            inputs = (
                f"it gets {spec.feature_channels} feature channels at stride {spec.stride} "
                f"from model.feature ({model.feature.name}) and {agg_spec.num_hypotheses} "
                f"hypotheses from model.sampler ({model.sampler.name})"
            )
            if agg_spec.previous_cost is not None:
                inputs += (
                    f", and a previous cost volume of {agg_spec.previous_cost.channels} "
                    f"groups x {agg_spec.previous_cost.num_hypotheses} hypotheses from "
                    f"model.aggregator ({model.aggregator.name}, stage {s})"
                )
            aggregator: CostAggregator = _build(
                registry,
                model.aggregator,
                "aggregator",
                s,
                lambda cls, cfg, sp=agg_spec: cls(cfg, sp),
                inputs,
            )
            self._adopt_shared(aggregator)
            reg_spec = RegularizerSpec(**_fields(agg_spec), cost_channels=aggregator.out_channels)
            regularizer: Regularizer = _build(
                registry,
                model.regularizer,
                "regularizer",
                s,
                lambda cls, cfg, sp=reg_spec: cls(cfg, sp),
                f"it gets {reg_spec.cost_channels} cost channels from model.aggregator "
                f"({model.aggregator.name}) and {reg_spec.num_hypotheses} hypotheses from "
                f"model.sampler ({model.sampler.name})",
            )
            self._adopt_shared(regularizer)
            for slot, comp in (
                ("sampler", sampler),
                ("aggregator", aggregator),
                ("regularizer", regularizer),
            ):
                _check_requires(s, slot, comp, provides, owners, previous is None)
            samplers.append(sampler)
            aggregators.append(aggregator)
            regularizers.append(regularizer)
            provides = ALWAYS_PROVIDED | {
                ContextKey.extra(k) for k in _provided(sampler, aggregator, regularizer)
            }
            names = (
                f"{model.sampler.name}, {model.aggregator.name} and "
                f"{model.regularizer.name} (stage {s + 1})"
            )
            owners = {"*": names}
            owners[PREVIOUS_COST] = f"{model.aggregator.name} (stage {s + 1} aggregator)"
            if aggregator.cost_spec is not None:
                provides = provides | {PREVIOUS_COST}
            previous = reg_spec
        self.samplers = nn.ModuleList(samplers)
        self.aggregators = nn.ModuleList(aggregators)
        self.regularizers = nn.ModuleList(regularizers)
        multiple = self.feature.size_multiple
        for s, reg in enumerate(regularizers):
            multiple = math.lcm(multiple, infos[s].stride * reg.size_multiple)
        self.size_multiple = multiple

    def _adopt_shared(self, component: Component) -> None:
        """Builds the shared modules ``component`` declares that no earlier one did (right
        after the component, so the order of random initialisation is the construction
        order)."""
        for key, factory in component.shared_modules().items():
            self.shared.build(key, factory)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(
        cls,
        source: Any,
        overrides: list[str] | tuple[str, ...] = (),
        *,
        registry: Registry | None = None,
    ) -> CascadeMVSNet:
        """Builds from a :class:`Config`, :class:`ModelConfig`, preset name, file path or
        raw mapping."""
        if isinstance(source, Config | ModelConfig) and not overrides:
            return cls(source, registry=registry)
        return cls(load_config(source, overrides, registry=registry), registry=registry)

    @property
    def strides(self) -> list[int]:
        return [info.stride for info in self.feature.feature_info]

    # ------------------------------------------------------------------ forward
    def extract_features(self, images: Tensor) -> list[Tensor]:
        """Per-stage features :math:`(B, V, C_s, h_s, w_s)` of :math:`(B, V, 3, H, W)`.

        Eval mode: images in batches of at most ``model.eval_feature_batch_pixels`` pixels.
        Training mode: one call per view in view order, so each view has its own BatchNorm
        statistics (as the official ICG-MVSNet and MVSTER training), or one call for all
        views with ``model.train_feature_batches: joint``.
        """
        B, V = images.shape[:2]
        model = self.config.model
        if self.training:
            if model.train_feature_batches == "joint":
                feats = self._run(
                    "features", self.feature, images.reshape(B * V, *images.shape[2:])
                )
                return [f.view(B, V, *f.shape[1:]) for f in feats]
            per_view = [self._run("features", self.feature, images[:, v]) for v in range(V)]
            return [torch.stack([pv[s] for pv in per_view], dim=1) for s in range(self.num_stages)]
        flat = images.reshape(B * V, *images.shape[2:])
        step = max(1, model.eval_feature_batch_pixels // (flat.shape[-2] * flat.shape[-1]))
        if step >= B * V:
            feats = self.feature(flat)
            return [f.view(B, V, *f.shape[1:]) for f in feats]
        levels: list[Tensor] = []
        for i in range(0, B * V, step):
            chunk = self.feature(flat[i : i + step])
            if not levels:
                levels = [f.new_empty(B * V, *f.shape[1:]) for f in chunk]
            for level, f in zip(levels, chunk):
                level[i : i + step] = f
            del chunk
        return [level.view(B, V, *level.shape[1:]) for level in levels]

    def stage_context(
        self, stage: int, batch: MVSBatch, previous: StageOutput | None
    ) -> StageContext:
        stride = self.strides[stage]
        H, W = batch.image_size
        return StageContext(
            index=stage,
            stride=stride,
            intrinsics=scale_intrinsics(batch.intrinsics, 1.0 / stride),
            cam_from_world=batch.cam_from_world,
            depth_range=batch.depth_range,
            images=batch.images,
            size=(-(-H // stride), -(-W // stride)),
            previous=previous,
            shared=self.shared,
        )

    def forward_stage(
        self, stage: int, features: Tensor, ctx: StageContext, hypotheses: Tensor | None = None
    ) -> StageOutput:
        """Runs one stage on its features :math:`(B, V, C, h, w)`.

        Args:
            hypotheses: optional :math:`(B, D, h, w)` to evaluate instead of the sampler's.
        """
        name = f"stage{stage}"
        device = features.device
        if hypotheses is None:
            with record_function(f"{name}.sample"), _full_precision(device):
                hypotheses = self.samplers[stage](ctx)
        aggregator = self.aggregators[stage]
        _release_heap(device)
        warped: Tensor | _SourceStream
        if (
            aggregator.streams_sources
            and not torch.is_grad_enabled()
            and not torch.compiler.is_compiling()
        ):
            # inference: each source is warped as the aggregator reaches it (not in a
            # compiled or exported graph, which plans its own memory: there a loop over the
            # sources only multiplies the graph's operators)
            warped = _SourceStream(name, features[:, 1:], ctx.proj_src_from_ref, hypotheses)
        else:
            with record_function(f"{name}.warp"), _full_precision(device):
                warped = plane_sweep(features[:, 1:], ctx.proj_src_from_ref, hypotheses)
        with record_function(f"{name}.aggregate"), self._autocast(device):
            agg = aggregator(features[:, 0], warped, ctx)
        # the features are not needed after aggregation: where the caller handed over its
        # only reference (as forward does), they are freed before the regularizer runs
        del warped, features
        _release_heap(device)
        with record_function(f"{name}.regularize"), self._autocast(device):
            logits = self._run("regularizers", self.regularizers[stage], agg.volume, ctx)
        with record_function(f"{name}.head"), _full_precision(device):
            prob = torch.softmax(logits.float(), dim=1)
            depth, confidence = self.head(prob, hypotheses)
        logits = logits.float()
        shared = agg.shared.detach() if agg.shared is not None else None
        out = StageOutput(depth, confidence, prob, hypotheses, cost=shared, logits=logits)
        components = (self.samplers[stage], self.aggregators[stage], self.regularizers[stage])
        for comp in cast("tuple[Component, ...]", components):
            if comp.provides:
                extras = comp.stage_extras(out, ctx)
                if set(extras) != set(comp.provides):
                    raise RuntimeError(
                        f"{comp.component_name()} declares extras {sorted(comp.provides)} "
                        f"but stage_extras returned {sorted(extras)}"
                    )
                out.extras.update(extras)
        return out

    def forward(self, batch: MVSBatch) -> MVSOutput:
        H, W = batch.image_size
        if not batch.images.is_contiguous():  # e.g. stacked from HWC arrays
            batch = replace(batch, images=batch.images.contiguous())
        padded = self.pad_batch(batch)
        with record_function("features"), self._autocast(padded.images.device):
            features = self.extract_features(padded.images)
        features = [f.float() if f.dtype in _LOW else f for f in features]
        stages: list[StageOutput] = []
        previous: StageOutput | None = None
        for s in range(self.num_stages):
            ctx = self.stage_context(s, padded, previous)
            # hand the stage its features without keeping a reference here: they are
            # freed inside the stage, once aggregated
            out = self.forward_stage(s, _take(features, s), ctx)
            stages.append(out)
            previous = out.detached()
        confidence = upsample_confidence(stages[-1].confidence, padded.image_size)
        if padded is not batch:
            stages = [_crop_stage(o, H, W, stride) for o, stride in zip(stages, self.strides)]
            confidence = confidence[..., :H, :W]
        return MVSOutput(stages=stages, depth=stages[-1].depth[..., :H, :W], confidence=confidence)

    def set_precision(self, precision: Precision) -> CascadeMVSNet:
        """Sets :attr:`precision`; returns the network."""
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
        self.precision = precision
        return self

    def set_gradient_checkpointing(
        self, parts: tuple[str, ...] | list[str] | frozenset[str] = CHECKPOINT_PARTS
    ) -> CascadeMVSNet:
        """Recomputes the activations of ``parts`` (of :data:`CHECKPOINT_PARTS`) in the
        backward of a training forward instead of keeping them: less peak memory, one
        more forward of those parts per step. Gradients and BatchNorm buffers are those
        of a step without it (the recomputation does not update running statistics
        again). ``()`` turns it off. Returns the network."""
        unknown = sorted(set(parts) - set(CHECKPOINT_PARTS))
        if unknown:
            raise ValueError(
                f"gradient checkpointing parts must be among {', '.join(CHECKPOINT_PARTS)}, "
                f"got {', '.join(map(repr, unknown))}"
            )
        self.gradient_checkpointing = frozenset(parts)
        return self

    def _run(self, part: str, module: nn.Module, *args: Any) -> Any:
        """``module(*args)``, checkpointed when ``part`` is in
        :attr:`gradient_checkpointing` and autograd records a training forward."""
        if part not in self.gradient_checkpointing or not (
            self.training and torch.is_grad_enabled()
        ):
            return module(*args)
        return checkpoint(
            module,
            *args,
            use_reentrant=False,
            context_fn=lambda: (contextlib.nullcontext(), _KeepBatchNormBuffers(module)),
        )

    @contextlib.contextmanager
    def _autocast(self, device: torch.device) -> Iterator[None]:
        dtype = PRECISIONS[self.precision]
        if dtype is None:
            yield
            return
        with torch.autocast(device.type, dtype=dtype):
            yield

    def pad_batch(self, batch: MVSBatch) -> MVSBatch:
        """Pads images at the bottom and right (replicating the border) to
        :attr:`size_multiple`; intrinsics are unchanged."""
        H, W = batch.image_size
        m = self.size_multiple
        ph, pw = (-H) % m, (-W) % m
        if not ph and not pw:
            return batch
        if not self.config.model.pad_to_multiple:
            raise ValueError(
                f"image size {H}x{W} is not a multiple of {m}, which this "
                f"network needs (set model.pad_to_multiple: true to pad)"
            )
        B, V = batch.images.shape[:2]
        images = F.pad(batch.images.reshape(B * V, 3, H, W), (0, pw, 0, ph), mode="replicate")
        return replace(batch, images=images.reshape(B, V, 3, H + ph, W + pw), depth=None, mask=None)


_LOW = (torch.bfloat16, torch.float16)


class _KeepBatchNormBuffers:
    """While a checkpointed part is recomputed: restores the BatchNorm buffers of
    ``module`` afterwards, so that the recomputation does not count as another update of
    the running statistics."""

    def __init__(self, module: nn.Module) -> None:
        self.buffers = [
            b
            for m in module.modules()
            if isinstance(m, nn.modules.batchnorm._BatchNorm)
            for b in m.buffers()
        ]
        self.saved: list[Tensor] = []

    def __enter__(self) -> None:
        self.saved = [b.detach().clone() for b in self.buffers]

    def __exit__(self, *exc: object) -> None:
        with torch.no_grad():
            for b, saved in zip(self.buffers, self.saved):
                b.copy_(saved)
        self.saved = []


class _SourceStream:
    """:class:`~mvskit.kernel.interfaces.WarpedSources` of one stage: source ``i`` is warped
    (:func:`plane_sweep`, at full precision) when the aggregator reaches it."""

    def __init__(self, name: str, src: Tensor, proj: Tensor, hypotheses: Tensor) -> None:
        self.name, self.src, self.proj, self.hypotheses = name, src, proj, hypotheses

    def __len__(self) -> int:
        return int(self.src.shape[1])

    def __iter__(self) -> Iterator[Tensor]:
        for i in range(len(self)):
            with record_function(f"{self.name}.warp"), _full_precision(self.src.device):
                part = plane_sweep(self.src[:, i : i + 1], self.proj[:, i : i + 1], self.hypotheses)
            yield part
            del part


def _take(items: list[Any], index: int) -> Any:
    """``items[index]``, leaving ``None`` in its place (the list no longer holds it)."""
    item, items[index] = items[index], None
    return item


def _full_precision(device: torch.device) -> contextlib.AbstractContextManager[Any]:
    """Turns off an enclosing ``torch.autocast`` (e.g. AMP training) for the parts that
    stay float32: hypotheses, plane-sweep geometry, softmax and depth head."""
    if torch.is_autocast_enabled(device.type):
        return torch.autocast(device.type, enabled=False)
    return contextlib.nullcontext()


def _crop_stage(out: StageOutput, H: int, W: int, stride: int) -> StageOutput:
    h, w = -(-H // stride), -(-W // stride)
    cost = out.cost[..., :h, :w] if out.cost is not None else None
    logits = out.logits[..., :h, :w] if out.logits is not None else None
    return StageOutput(
        depth=out.depth[..., :h, :w],
        confidence=out.confidence[..., :h, :w],
        prob=out.prob[..., :h, :w],
        hypotheses=out.hypotheses[..., :h, :w],
        cost=cost,
        logits=logits,
        extras={k: v[..., :h, :w] for k, v in out.extras.items()},
    )


def _build(
    registry: Registry,
    choice: ComponentChoice,
    slot: str,
    stage: int | None,
    make: Any,
    inputs: str = "",
) -> Any:
    entry = registry.get(slot_named(slot).kind, choice.name)
    where = f"model.{slot} ({choice.name}" + (f", stage {stage + 1})" if stage is not None else ")")
    try:
        return make(entry.cls, choice.config(stage or 0))
    except AssemblyError:
        raise
    except (ValueError, TypeError) as exc:
        raise AssemblyError(f"{where}: {exc}" + (f" ({inputs})" if inputs else "")) from exc


def _fields(spec: Any) -> dict[str, Any]:
    """The fields of a spec record, to build the next slot's spec from."""
    return {f.name: getattr(spec, f.name) for f in fields(spec)}


def _provided(*components: Component) -> set[str]:
    keys: set[str] = set()
    for comp in components:
        keys |= set(comp.provides)
    return keys


def _check_requires(
    stage: int, slot: str, comp: Any, provides: frozenset[str], owners: dict[str, str], first: bool
) -> None:
    try:
        needs = {ContextKey(key) for key in comp.requires}
    except ValueError as exc:
        raise AssemblyError(
            f"model.{slot} ({comp.component_name()}, stage {stage + 1}) declares {exc}"
        ) from None
    missing = sorted(needs - provides)
    if not missing:
        return
    name = comp.component_name()
    if first:
        raise AssemblyError(
            f"model.{slot} ({name}, stage {stage + 1}) needs "
            f"{', '.join(missing)}, but stage 1 has no previous stage; "
            f"configure it without that input at stage 1"
        )
    whom = "; ".join(
        f"{m} is not provided" + (f" by {owners.get(m, owners.get('*'))}" if owners else "")
        for m in missing
    )
    raise AssemblyError(
        f"model.{slot} ({name}, stage {stage + 1}) needs {', '.join(missing)}: {whom}"
    )


def build_network(
    source: Any, overrides: list[str] | tuple[str, ...] = (), *, registry: Registry | None = None
) -> CascadeMVSNet:
    """Builds a network from a config object, preset name, YAML path or mapping."""
    return CascadeMVSNet.from_config(source, overrides, registry=registry)
