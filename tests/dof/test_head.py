"""ScatterHead: the blur's gradient reaches the rendered disparity (method.depth_gradient=true) or not,
the lens learns either way, and the blurred colours are the same."""

from __future__ import annotations

import pytest
import torch

from dofnerf.config import compose
from dofnerf.dof.head import ScatterHead


def _inputs(seed=0):
    g = torch.Generator().manual_seed(seed)
    colour = torch.rand(1, 10, 12, 3, generator=g, dtype=torch.float64).requires_grad_()
    disparity = (0.2 + 0.6 * torch.rand(1, 10, 12, generator=g, dtype=torch.float64)).requires_grad_()
    K = torch.tensor([6.0], dtype=torch.float64, requires_grad=True)
    focus = torch.tensor([0.5], dtype=torch.float64, requires_grad=True)
    return colour, disparity, K, focus


@pytest.mark.parametrize("depth_gradient", [True, False])
def test_depth_gradient_switch(depth_gradient):
    colour, disparity, K, focus = _inputs()
    head = ScatterHead(gamma=2.0, depth_gradient=depth_gradient)
    out, radius, ran = head({"rgb": colour}, disparity, K, focus)
    assert ran
    (out["rgb"] * torch.linspace(0, 1, out["rgb"].numel(), dtype=torch.float64).reshape(out["rgb"].shape)).sum().backward()
    assert colour.grad.abs().sum() > 0 and K.grad.abs() > 0 and focus.grad.abs() > 0
    if depth_gradient:
        assert disparity.grad is not None and disparity.grad.abs().sum() > 0
    else:
        assert disparity.grad is None  # the field's geometry gets nothing from the blur


def test_the_blur_does_not_depend_on_the_switch():
    outs = []
    for flag in (True, False):
        colour, disparity, K, focus = _inputs(1)
        outs.append(ScatterHead(gamma=2.0, depth_gradient=flag)({"rgb": colour}, disparity, K, focus)[0]["rgb"])
    assert torch.equal(outs[0].detach(), outs[1].detach())


def test_config_default_keeps_the_gradient():
    assert compose(["method=dof"]).method.depth_gradient is True
