"""``baselines.mvster_ot``: MVSTER's optimal-transport depth loss.

Per stage, with the ground truth at the stage's pixels (``mvskit.losses.targets``):

- the target is a one-hot ``mu`` at the hypothesis nearest the ground truth *in depth*
  (first index on ties); the prediction ``nu`` is the probability volume;
- the cost between planes is their index distance ``M_ij = |i - j|``;
- log-domain Sinkhorn from ``u = v = 0``, ``iterations`` times:
  ``v_j = log(mu_j + 1e-12) - LSE_i(M_ij / eps + u_i)``, then
  ``u_i = log(nu_i + 1e-12) - LSE_j(M_ij / eps + v_j)``;
  the plan is ``T_ij = exp(M_ij / eps + u_i + v_j)``. Note the **+M/eps**: it is what the
  official implementation computes (and trains with), not the textbook ``-M/eps``;
- the stage term is the mean over the batch's valid pixels of ``sum_ij T_ij M_ij``
  (0 when a stage has no valid pixel);
- total = sum of the stages weighted by ``stage_weights``.

The official recipe runs 10 iterations with ``eps = 1`` and unit stage weights; its
monocular L1 term has weight 0 there and is not part of this loss. Gradients reach the
network through the probabilities only.
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field
from torch import Tensor

from mvskit.kernel.records import MVSBatch, StageOutput
from mvskit.losses.stage import StageLoss, StageLossConfig
from mvskit.losses.targets import StageTarget


def sinkhorn_plan(prob: Tensor, target: Tensor, iterations: int, eps: float) -> Tensor:
    """The transport plan :math:`(N, D, D)` (axis 1: predicted plane, axis 2: target).

    Args:
        prob: :math:`(N, D)` predicted distributions.
        target: :math:`(N, D)` target distributions.
    """
    D = prob.shape[-1]
    idx = torch.arange(D, device=prob.device, dtype=prob.dtype)
    cost = (idx.view(-1, 1) - idx.view(1, -1)).abs() / eps
    log_mu = torch.log(target + 1e-12)
    log_nu = torch.log(prob + 1e-12)
    u = torch.zeros_like(log_nu)
    v = torch.zeros_like(log_mu)
    for _ in range(iterations):
        v = log_mu - torch.logsumexp(cost + u.unsqueeze(2), dim=1)
        u = log_nu - torch.logsumexp(cost + v.unsqueeze(1), dim=2)
    return torch.exp(cost + u.unsqueeze(2) + v.unsqueeze(1))


def ot_stage_loss(
    prob: Tensor, hypotheses: Tensor, gt: Tensor, valid: Tensor, iterations: int, eps: float
) -> Tensor:
    """Mean transport cost over valid pixels.

    Args:
        prob, hypotheses: :math:`(B, D, h, w)`; gt: :math:`(B, h, w)`; valid: boolean
            :math:`(B, h, w)`.
    """
    D = prob.shape[1]
    with torch.no_grad():
        index = (hypotheses - gt.unsqueeze(1)).abs().argmin(dim=1)
    keep = valid.reshape(-1)
    if not bool(keep.any()):
        return prob.sum() * 0
    nu = prob.permute(0, 2, 3, 1).reshape(-1, D)[keep]
    mu = torch.nn.functional.one_hot(index.reshape(-1)[keep], D).to(prob.dtype)
    plan = sinkhorn_plan(nu, mu, iterations, eps)
    idx = torch.arange(D, device=prob.device, dtype=prob.dtype)
    cost = (idx.view(-1, 1) - idx.view(1, -1)).abs()
    return (plan * cost).sum(dim=(1, 2)).mean()


class OptimalTransportLoss(StageLoss):
    """Sinkhorn optimal transport between predicted and one-hot target distributions."""

    class Config(StageLossConfig):
        type: Literal["baselines.mvster_ot"] = "baselines.mvster_ot"
        iterations: int = Field(10, ge=1, description="Sinkhorn iterations")
        epsilon: float = Field(1.0, gt=0, description="entropic regularisation eps")

    def __init__(self, config: Config, num_stages: int) -> None:
        super().__init__(config, num_stages)
        self.iterations = config.iterations
        self.eps = config.epsilon

    def stage_term(
        self, s: int, stage: StageOutput, target: StageTarget, batch: MVSBatch
    ) -> tuple[Tensor, dict[str, Tensor]]:
        ot = ot_stage_loss(
            stage.prob, stage.hypotheses, target.depth, target.mask, self.iterations, self.eps
        )
        return ot, {f"ot/stage{s}": ot.detach()}
