"""The tiny CVA network the ``icg.cva`` tests share."""

from __future__ import annotations

import copy

import torch

from mvskit.network import CascadeMVSNet
from mvskit.testing.conformance import BASE_MODEL


def tiny_cva(
    n_c: int,
    n_f: int,
    share: bool = False,
    *,
    temperature: float = 2.0,
    dtype: torch.dtype = torch.float64,
) -> CascadeMVSNet:
    """The conformance suite's tiny network (groups 8, 8, 4, 4; D = 4, 4, 3, 3) with CVA of
    ``n_c`` coarse and ``n_f`` fine channels, stage 2's branches shared when ``share``;
    weights from seed 0, in eval mode."""
    model = copy.deepcopy(BASE_MODEL)
    model["aggregator"] = {
        "type": "icg.cva",
        "groups": [8, 8, 4, 4],
        "temperature": temperature,
        "coarse_channels": n_c,
        "fine_channels": n_f,
        "share_branches": [False, share, False, False],
    }
    torch.manual_seed(0)
    return CascadeMVSNet.from_config({"model": model}).to(dtype).eval()
