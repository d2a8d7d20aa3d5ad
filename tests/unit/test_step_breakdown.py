"""The training-step breakdown: forward and backward time charged to the part that made it."""

from __future__ import annotations

import pytest
import torch
from torch import nn
from torch.profiler import record_function

from mvskit import CascadeMVSNet, load_config
from mvskit.profiling.step_breakdown import (
    STAGE_PARTS,
    StepBreakdown,
    format_convolution_bound,
    format_step_breakdown,
    format_step_comparison,
    mean_breakdown,
    profile_step,
)
from mvskit.training.batching import concat_batches
from mvskit.training.run import build_loss
from mvskit.training.trainer import Trainer
from tests.training.helpers import RandomScenes


class _Toy(nn.Module):
    """Two differentiable scopes, one nested in another, and one without autograd."""

    def __init__(self) -> None:
        super().__init__()
        self.features = nn.Conv2d(3, 8, 3, padding=1)
        self.head = nn.Conv2d(8, 8, 3, padding=1)
        self.mix = nn.Parameter(torch.eye(32 * 48) / 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with record_function("features"):
            f = self.features(x)
        with record_function("stage0.aggregate"):
            with record_function("stage0.warp"):
                # a large product: the warp's time dwarfs the enclosing scope's own
                w = (f.flatten(2) @ self.mix).view_as(f)
            a = f * w
        with record_function("stage0.sample"), torch.no_grad():
            torch.linspace(0, 1, 64).cumsum(0)
        with record_function("stage0.regularize"):
            return self.head(a)


def _toy_step() -> tuple[_Toy, object]:
    torch.manual_seed(0)
    net = _Toy()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    x = torch.randn(2, 3, 32, 48)

    def step() -> None:
        opt.zero_grad()
        out = net(x)
        with record_function("loss"):
            loss = out.square().mean()
        loss.backward()
        opt.step()

    return net, step


def test_backward_time_goes_to_the_scope_whose_operators_made_it() -> None:
    _, step = _toy_step()
    b = profile_step(step, repeats=2)
    for scope in ("features", "stage0.aggregate", "stage0.warp", "stage0.regularize", "loss"):
        assert b.forward[scope] > 0, scope
        assert b.backward[scope] > 0, scope  # differentiated outside every scope
    # an operator run without autograd leaves no backward to charge
    assert b.forward["stage0.sample"] > 0 and "stage0.sample" not in b.backward
    # the convolutions' backward is in the scopes that ran them
    names = [n for n, _, _ in b.backward_ops]
    assert "ConvolutionBackward0" in names
    assert b.optimizer_s > 0 and b.other_backward_s > 0  # Adam; AccumulateGrad
    charged = sum(b.forward.values()) + sum(b.backward.values())
    assert charged + b.optimizer_s + b.other_backward_s <= b.total_s * 1.0001
    assert b.other_s >= -1e-6 * b.total_s


def test_a_nested_scope_counts_for_itself_not_for_the_enclosing_one() -> None:
    _, step = _toy_step()
    b = profile_step(step)
    # the aggregate's own forward is one small product; the warp inside it, a large one
    fwd_agg, fwd_warp = b.forward["stage0.aggregate"], b.forward["stage0.warp"]
    assert 0 < 5 * fwd_agg < fwd_warp
    # part() sums a part over the stages; features and loss have no stage
    assert b.part("warp") == (fwd_warp, b.backward["stage0.warp"])
    assert b.part("features") == (b.forward["features"], b.backward["features"])
    assert b.part("head") == (0.0, 0.0)


def test_round_trip_and_tables() -> None:
    _, step = _toy_step()
    b = profile_step(step)
    again = StepBreakdown.from_dict(b.to_dict())
    assert again == b
    text = format_step_breakdown(b)
    for word in ("features", *STAGE_PARTS, "loss", "optimizer", "other backward", "stage 1"):
        assert word in text
    slower = StepBreakdown.from_dict(b.to_dict())
    slower.forward = {k: 2 * v for k, v in b.forward.items()}
    slower.backward = {k: 2 * v for k, v in b.backward.items()}
    slower.total_s = 2 * b.total_s
    table = format_step_comparison({"base": b, "twice": slower}, "base")
    assert "twice /base" in table
    row = next(line for line in table.splitlines() if line.startswith("features"))
    assert row.split()[-1] == "2.00"
    assert next(ln for ln in table.splitlines() if ln.startswith("step")).split()[-1] == "2.00"
    with pytest.raises(ValueError, match="no breakdown labelled 'other'"):
        format_step_comparison({"base": b}, "other")
    with pytest.raises(ValueError, match="repeats must be at least 1"):
        profile_step(step, repeats=0)


def test_the_trainer_step_is_charged_to_every_part_of_every_stage() -> None:
    cfg = load_config("icg_mvsnet", ["train.batch_size=2"])
    torch.manual_seed(0)
    net = CascadeMVSNet(cfg)
    loss = build_loss(cfg, net.num_stages)
    trainer = Trainer(net, loss, cfg.train, steps_per_epoch=10, total_steps=10)
    ds = RandomScenes(2)
    batch = concat_batches([ds[0], ds[1]])
    b = profile_step(lambda: trainer.train_step(batch))
    for s in range(net.num_stages):
        for part in ("warp", "aggregate", "regularize", "head"):
            assert b.forward[f"stage{s}.{part}"] > 0, (s, part)
        assert b.backward[f"stage{s}.regularize"] > 0
        assert b.backward[f"stage{s}.warp"] > 0  # the features' gradient through the warp
    assert b.backward["features"] > 0 and b.forward["loss"] > 0
    assert b.optimizer_s > 0


def test_convolution_kernels_are_timed_across_the_parts() -> None:
    _, step = _toy_step()
    b = profile_step(step, repeats=2)
    # two convolutions forward and backward, in the features and regularize scopes
    assert 0 < b.convolution_s < b.total_s
    assert b.convolution_s < sum(b.part("features")) + sum(b.part("regularize"))
    assert "convolution kernels" in format_step_breakdown(b)
    assert b.operator_s["aten::convolution_backward"] > 0 and b.operator_s["aten::mm"] > 0
    text = format_convolution_bound({"a": b, "b": b}, "a")
    ops = text.split("the costliest other operators")[1]
    assert "aten::mm" in ops and "convolution" not in ops

    # a step without convolutions has none, even with a product as large
    mix = nn.Parameter(torch.randn(256, 256))
    opt = torch.optim.SGD([mix], lr=0.1)

    def plain() -> None:
        opt.zero_grad()
        with record_function("features"):
            y = (mix @ mix).square().mean()
        y.backward()
        opt.step()

    assert profile_step(plain).convolution_s == 0.0


def test_the_convolution_bound() -> None:
    ref = StepBreakdown(total_s=6.0, convolution_s=3.0)
    row = StepBreakdown(total_s=5.0, convolution_s=2.0)
    text = format_convolution_bound({"ref": ref, "mine": row}, "ref")
    line = next(ln for ln in text.splitlines() if ln.startswith("mine "))
    assert line.split()[1:] == ["2.000", "3.000", "5.000", "40%"]
    # 6 / 2 = 3x with nothing but the convolutions; 1.5x needs 6 / 1.5 - 2 = 2 s of rest
    assert "= 3.00x" in text and "fall to 2.000 s (67% of its rest now)" in text
    tight = format_convolution_bound({"ref": ref, "mine": row}, "ref", target=4.0)
    assert "below zero" in tight
    none = format_convolution_bound({"ref": ref, "row": StepBreakdown(total_s=1.0)}, "ref")
    assert "no convolution kernels" in none
    assert StepBreakdown.from_dict(row.to_dict()) == row
    old = row.to_dict()
    del old["convolution_s"]  # a breakdown saved before the field existed
    assert StepBreakdown.from_dict(old).convolution_s == 0.0
    with pytest.raises(ValueError, match="no breakdown labelled 'x'"):
        format_convolution_bound({"ref": ref}, "x")


def test_the_mean_of_breakdowns() -> None:
    a = StepBreakdown({"features": 1.0}, {"features": 2.0}, 0.5, 0.25, 4.0, [("X", 1.0, 2.0)])
    b = StepBreakdown({"loss": 1.0}, {"features": 4.0}, 1.5, 0.75, 8.0, [("X", 3.0, 2.0)])
    m = mean_breakdown([a, b])
    assert m.forward == {"features": 0.5, "loss": 0.5} and m.backward == {"features": 3.0}
    assert (m.other_backward_s, m.optimizer_s, m.total_s) == (1.0, 0.5, 6.0)
    assert m.backward_ops == [("X", 2.0, 2.0)]
    c = mean_breakdown([StepBreakdown(convolution_s=1.0), StepBreakdown(convolution_s=2.0)])
    assert c.convolution_s == 1.5
    with pytest.raises(ValueError, match="at least one"):
        mean_breakdown([])
