"""Depth heads: from a probability volume and its hypotheses to a depth map.

``winner_take_all`` takes the argmax of the float32 probabilities with the **first**
maximal index winning ties (PyTorch's ``max`` along a dimension), as the official cascade
implementations do; taking the argmax of the logits is not equivalent, because the softmax
rounds near-equal logits to exactly equal probabilities. ``soft_argmax`` is the expectation
of the hypotheses under the probabilities (differentiable, sub-plane precision).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def winner_take_all(prob: Tensor, hypotheses: Tensor) -> tuple[Tensor, Tensor]:
    """``(depth, confidence)``, both :math:`(B, H, W)`, from :math:`(B, D, H, W)` inputs."""
    confidence, index = prob.max(dim=1, keepdim=True)
    depth = torch.gather(hypotheses, 1, index).squeeze(1)
    return depth, confidence.squeeze(1)


def soft_argmax(prob: Tensor, hypotheses: Tensor) -> tuple[Tensor, Tensor]:
    """Expected depth and the probability of the plane nearest to it."""
    depth = (prob * hypotheses).sum(dim=1)
    nearest = (hypotheses - depth.unsqueeze(1)).abs().argmin(dim=1, keepdim=True)
    confidence = torch.gather(prob, 1, nearest).squeeze(1)
    return depth, confidence


HEADS = {"wta": winner_take_all, "soft_argmax": soft_argmax}


def upsample_confidence(confidence: Tensor, size: tuple[int, int]) -> Tensor:
    """Bilinear ``align_corners=True`` resize of :math:`(B, h, w)` maps to ``size``."""
    if tuple(confidence.shape[-2:]) == tuple(size):
        return confidence
    return F.interpolate(
        confidence.unsqueeze(1), size=list(size), mode="bilinear", align_corners=True
    ).squeeze(1)
