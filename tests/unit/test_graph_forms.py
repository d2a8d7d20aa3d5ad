"""While torch compiles or exports a graph (``torch.compiler.is_compiling()``), the
inference paths that loop for memory (the sources visited one at a time, the correlation
one group at a time, the plane convolutions' in-place sums into slices, the regularizer's
banded skip sums) take whole-tensor forms with fewer, larger operators. Those forms must
compute what the eager paths compute: here they run eagerly with the flag forced on."""

from __future__ import annotations

from unittest import mock

import pytest
import torch
import torch.nn.functional as F

from mvskit import CascadeMVSNet, load_config
from mvskit.nn.correlation import group_correlation
from mvskit.nn.layers import PlaneConv3d
from mvskit.profiling.forward import bench_batch


def _compiling():
    return mock.patch("torch.compiler.is_compiling", return_value=True)


@pytest.mark.parametrize("depth", [1, 2, 5])
@pytest.mark.parametrize("channels_last", [False, True])
def test_plane_convolution_graph_form_is_the_3d_convolution(
    depth: int, channels_last: bool
) -> None:
    torch.manual_seed(0)
    conv = PlaneConv3d(6, 5, 3, 1, 1)
    B, H, W = 2, 9, 11
    x = torch.randn(B * depth, 6, H, W)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    eager = conv(x, depth)
    with _compiling():
        graph = conv(x, depth)
    volume = x.view(B, depth, 6, H, W).permute(0, 2, 1, 3, 4)
    expected = F.conv3d(volume, conv.weight, None, 1, 1).permute(0, 2, 1, 3, 4)
    expected = expected.reshape(B * depth, 5, H, W)
    torch.testing.assert_close(graph, eager, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(graph, expected, rtol=1e-5, atol=1e-5)
    # a wrong shift moves whole planes: far beyond the rounding allowed above
    if depth > 1:
        assert not torch.allclose(graph[1:], expected[:-1], atol=1e-2)


def test_correlation_graph_form_equals_the_group_loop() -> None:
    gen = torch.Generator().manual_seed(1)
    ref = torch.randn(2, 8, 5, 6, generator=gen)
    warped = torch.randn(2, 3, 8, 4, 5, 6, generator=gen)
    with torch.no_grad():
        eager = group_correlation(ref, warped, 4)
        with _compiling():
            graph = group_correlation(ref, warped, 4)
    torch.testing.assert_close(graph, eager, rtol=0, atol=1e-6)


@pytest.mark.parametrize("preset", ["icg_mvsnet", "mvster"])
def test_network_graph_forms_give_the_eager_depths(preset: str) -> None:
    torch.manual_seed(0)
    net = CascadeMVSNet(load_config(preset, [])).eval()
    batch = bench_batch((64, 96), 3, 1)
    with torch.no_grad():
        eager = net(batch)
        with _compiling():
            graph = net(batch)
    for a, b in zip(graph.stages, eager.stages, strict=True):
        torch.testing.assert_close(a.confidence, b.confidence, rtol=1e-4, atol=1e-5)
        # random weights give nearly uniform probabilities, so rounding may flip a
        # near-tie of the winner-take-all depth: allow a few pixels to differ
        close = torch.isclose(a.depth, b.depth, rtol=1e-4).float().mean()
        assert close >= 0.98
