"""Training-step parity with the official ICG-MVSNet trainer (``train_trace/``).

Follows the checks of the fixture's README, strongest first: step-1 forward and loss,
BatchNorm buffers after step 1, step-1 gradients, the first Adam step with the official
gradients, the warm-up schedule, and a 5-step replay. The network, loss, optimiser and
schedule come from the ``icg_mvsnet`` preset; sizes (stages, hypotheses, groups, widths,
batch shapes, steps) are read from the fixture files.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch
from mvskit_icg.convert import KEY_MAP

import mvskit
from mvskit.kernel.config import load_config
from mvskit.kernel.records import MVSBatch
from mvskit.kernel.registry import get_registry
from mvskit.training.trainer import Trainer
from tests.parity.conftest import fixture_dir
from tests.parity.official import batch_from_official, stage_keys

#: Parameters whose true gradient is 0 (README "Inert" tensors), official names.
INERT = (r"reg\.\d+\.prob\.bias", r"feature\.intraview\d+\.conv1\.bias")
BN_BUFFERS = ("running_mean", "running_var", "num_batches_tracked")


def _is_inert(official_key: str) -> bool:
    return any(re.fullmatch(p, official_key) for p in INERT)


class Trace:
    def __init__(self, folder: Path) -> None:
        load = lambda name: torch.load(folder / name, map_location="cpu", weights_only=True)  # noqa: E731
        self.trace = load("trace.pt")
        self.raw_batches = load("trace_batches.pt")
        self.keys = stage_keys(self.raw_batches[0]["proj_matrices"])
        self.batches = [self._batch(b) for b in self.raw_batches]
        self.state, _ = KEY_MAP.apply(self.trace["initial_state_dict"])
        self.overrides = self._overrides()

    def _batch(self, raw: dict) -> MVSBatch:
        batch = batch_from_official(raw)
        finest = self.keys[-1]
        depth, mask = raw["depth"][finest], raw["mask"][finest] > 0.5
        H = depth.shape[-2]
        for key in self.keys:  # the loader's pyramids are strided samplings of the finest
            stride = H // raw["depth"][key].shape[-2]
            assert torch.equal(raw["depth"][key], depth[:, ::stride, ::stride]), key
            assert torch.equal(raw["mask"][key] > 0.5, mask[:, ::stride, ::stride]), key
        return MVSBatch(
            images=batch.images,
            intrinsics=batch.intrinsics,
            cam_from_world=batch.cam_from_world,
            depth_range=batch.depth_range,
            depth=depth,
            mask=mask,
        )

    def _overrides(self) -> list[str]:
        sd = self.trace["initial_state_dict"]
        kw = self.trace["config"]["model_kwargs"]
        S = len(self.keys)
        D = [self.trace["outputs_step1"][k]["hypo_depth"].shape[1] for k in self.keys]
        base = [sd[f"reg.{s}.conv0.conv.weight"].shape[0] for s in range(S)]
        share = [False] + [
            not any(k.startswith(f"cross_view_net.conv0_{s - 1}f.") for k in sd)
            for s in range(1, S)
        ]
        opt = self.trace["optimizer"]
        lr0 = float(self.trace["lr_per_step"][0])
        warm_iters = 500 if "warmup_iters=500" in opt["scheduler"] else None
        assert warm_iters is not None, "trace schedule description changed; update the test"
        return [
            f"model.num_stages={S}",
            f"model.sampler.num_hypotheses={D}",
            f"model.sampler.interval_ratio={kw['depth_interals_ratio'][:S]}",
            f"model.aggregator.groups={kw['group_cor_dim'][:S]}",
            f"model.aggregator.temperature={float(kw['attn_temp'])}",
            f"model.aggregator.share_branches={share}",
            f"model.regularizer.base_channels={base}",
            f"model.feature.base_channels={sd['feature.conv0.0.conv.weight'].shape[0]}",
            f"loss.stage_weights={[float(w) for w in self.trace['config']['dlossw'][:S]]}",
            f"train.batch_size={self.batches[0].batch_size}",
            f"train.optimizer.lr={opt['lr']}",
            f"train.optimizer.betas={list(opt['betas'])}",
            f"train.optimizer.eps={opt['eps']}",
            f"train.optimizer.weight_decay={opt['weight_decay']}",
            f"train.optimizer.amsgrad={str(opt['amsgrad']).lower()}",
            f"train.schedule.warmup_iters={warm_iters}",
            f"train.schedule.warmup_factor={lr0 / opt['lr']}",
        ]

    def trainer(self) -> Trainer:
        config = load_config("icg_mvsnet", self.overrides)
        net = mvskit.CascadeMVSNet(config)
        net.load_state_dict(self.state, strict=True)
        loss = (
            get_registry().get("loss", config.loss.name).cls(config.loss.config(), net.num_stages)
        )
        steps = len(self.batches)
        return Trainer(net, loss, config.train, steps_per_epoch=10**6, total_steps=steps)


@pytest.fixture(scope="module")
def tr() -> Trace:
    return Trace(fixture_dir("icg_mvsnet/train_trace"))


@pytest.fixture(scope="module")
def step1(tr: Trace):
    """A trainer after the step-1 backward (no update yet), its terms and outputs."""
    from mvskit.kernel.registry import Registry, use_registry

    with use_registry(Registry.from_entry_points(strict=True, disable="")):
        trainer = tr.trainer()
        outputs: dict[int, object] = {}
        hook = trainer.network.register_forward_hook(lambda _m, _i, out: outputs.setdefault(0, out))
        loss, terms, n = trainer.backward(tr.batches[0])
        hook.remove()
    return trainer, loss / n, {k: v / n for k, v in terms.items()}, outputs[0]


def test_step1_forward_and_loss(tr: Trace, step1) -> None:
    _, loss, terms, out = step1
    t = tr.trace
    assert loss.item() == pytest.approx(t["loss"][0].item(), rel=1e-5)
    for s, key in enumerate(tr.keys):
        ce = terms[f"ce/stage{s + 1}"].item()
        assert abs(ce - t["stage_ce_loss"][0, s].item()) <= 1e-5, (key, ce)
        # logged only; a fraction of pixels, so one moved near-tie pixel may change it
        ratio = terms[f"range_err/stage{s + 1}"].item()
        assert abs(ratio - t["range_err_ratio"][0, s].item()) <= 5e-3, (key, ratio)
        ref = t["outputs_step1"][key]
        mine = out.stages[s]
        same_h = (mine.hypotheses - ref["hypo_depth"]).abs() <= 1e-3 + 1e-5 * ref[
            "hypo_depth"
        ].abs()
        same_h = same_h.all(dim=1)
        same_d = (mine.depth - ref["depth"]).abs() <= 1e-3 + 1e-5 * ref["depth"].abs()
        assert same_h.float().mean() >= 0.995, (
            f"{key}: hypotheses differ on {1 - same_h.float().mean():.2%}"
        )
        assert same_d.float().mean() >= 0.995, (
            f"{key}: depths differ on {1 - same_d.float().mean():.2%}"
        )
        err = (mine.prob - ref["attn_weight"]).abs().amax(dim=1)[same_h]
        assert err.max() <= 1e-4, f"{key}: attn_weight max error {err.max():.2e}"


def test_bn_buffers_after_step1(tr: Trace, step1) -> None:
    trainer = step1[0]
    mine = trainer.network.state_dict()
    ref = tr.trace["buffers_after_step1"]
    assert len(ref) == sum(1 for k in mine if k.endswith(BN_BUFFERS))
    for key, value in ref.items():
        m = mine[KEY_MAP.map_key(key)]
        if key.endswith("num_batches_tracked"):
            assert int(m) == int(value), f"{key}: {int(m)} BN updates, official {int(value)}"
        else:
            err = ((m - value).abs() / (value.abs() + 1e-3)).max().item()
            assert err <= 2e-3, f"{key}: relative error {err:.2e}"


def test_step1_gradients(tr: Trace, step1) -> None:
    trainer = step1[0]
    params = dict(trainer.network.named_parameters())
    ref = tr.trace["grads_step1"]
    assert len(ref) == len(params)
    num = den = 0.0
    for key, g_ref in ref.items():
        if _is_inert(key):
            continue
        g = params[KEY_MAP.map_key(key)].grad
        assert g is not None, f"{key}: no gradient"
        num += (g.double() - g_ref.double()).pow(2).sum().item()
        den += g_ref.double().pow(2).sum().item()
    rel = (num / den) ** 0.5
    assert rel <= 0.1, f"step-1 gradients: relative L2 error {rel:.3e}"


def test_first_adam_step_and_schedule(tr: Trace) -> None:
    trainer = tr.trainer()
    lrs = tr.trace["lr_per_step"].tolist()
    eps = tr.trace["optimizer"]["eps"]
    trainer.backward(tr.batches[0])
    params = dict(trainer.network.named_parameters())
    before = {k: p.detach().clone() for k, p in params.items()}
    for key, g in tr.trace["grads_step1"].items():
        params[KEY_MAP.map_key(key)].grad = g.clone()
    lr, _ = trainer.apply_gradients()
    assert lr == pytest.approx(lrs[0], rel=1e-12)
    for key, g in tr.trace["grads_step1"].items():
        name = KEY_MAP.map_key(key)
        expected = before[name] - lrs[0] * g / (g.abs() + eps)
        torch.testing.assert_close(
            params[name].detach(),
            expected,
            rtol=1e-6,
            atol=1e-9,
            msg=lambda m, key=key: f"{key}: {m}",
        )
    for k in range(1, len(lrs)):
        assert trainer.optimizer.param_groups[0]["lr"] == pytest.approx(lrs[k], rel=1e-12)
        trainer.scheduler.step()


def test_full_replay(tr: Trace) -> None:
    trainer = tr.trainer()
    losses, ces = tr.trace["loss"], tr.trace["stage_ce_loss"]
    for k, batch in enumerate(tr.batches):
        result = trainer.train_step(batch)
        assert result.lr == pytest.approx(tr.trace["lr_per_step"][k].item(), rel=1e-12)
        assert result.loss == pytest.approx(losses[k].item(), rel=2e-2), f"step {k + 1}"
        for s in range(len(tr.keys)):
            ce = result.terms[f"ce/stage{s + 1}"]
            assert abs(ce - ces[k, s].item()) <= 0.15, f"step {k + 1} stage {s + 1}: {ce}"
