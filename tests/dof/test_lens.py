"""Lens parameters: smooth positive parametrisation, frozen flags, schedule, data-driven init."""

from __future__ import annotations

import pytest
import torch

from dofnerf.dof.init import MIN_DISPARITY_RANGE, candidate_grid, grid_search_lens
from dofnerf.dof.lens import (
    LEGACY_MIN_T_NDC,
    SOFTPLUS_INVERSE_MIN,
    LensParams,
    inverse_softplus,
    legacy_disparity,
)
from dofnerf.dof.schedule import JOINT, PRETRAIN, field_base_lr, joint_step, lr_at, phase_at


def test_inverse_softplus_round_trip_and_zero_guard():
    values = torch.tensor([1e-3, 0.5, 3.0, 25.0, 100.0])
    torch.testing.assert_close(torch.nn.functional.softplus(inverse_softplus(values)), values, rtol=1e-5, atol=1e-6)
    raw = inverse_softplus(torch.tensor([0.0]))  # K = 0: clamped, finite
    assert torch.isfinite(raw).all()
    assert float(torch.nn.functional.softplus(raw)) == pytest.approx(SOFTPLUS_INVERSE_MIN, rel=1e-3)


def test_lens_values_and_groups():
    lens = LensParams(5, init_K=torch.arange(5.0) + 1, init_focus_disparity=0.3)
    torch.testing.assert_close(lens.K(), torch.arange(5.0) + 1, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(lens.focus_disparity(torch.tensor([2])), torch.tensor([0.3]), rtol=1e-5, atol=1e-6)
    assert len(lens.param_groups()["lens"]) == 2
    frozen = LensParams(3, learn_aperture=False, learn_focus=False)
    assert frozen.param_groups()["lens"] == [] and not list(frozen.parameters())


def test_lens_pushed_towards_zero_keeps_a_gradient():
    """relu(x) + 1e-5 dies at 0; softplus keeps a (small) non-zero gradient and a finite value."""
    lens = LensParams(1, init_K=1e-4)
    lens.K().sum().backward()
    assert lens.raw_K.grad is not None and float(lens.raw_K.grad) > 0


def test_set_values_ignores_frozen_parameters():
    lens = LensParams(4, learn_aperture=True, learn_focus=False, init_focus_disparity=0.5)
    lens.set_values(torch.tensor([1, 2]), K=torch.tensor([2.0, 3.0]), focus_disparity=torch.tensor([0.9, 0.9]))
    torch.testing.assert_close(lens.K()[1:3], torch.tensor([2.0, 3.0]), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(lens.focus_disparity(), torch.full((4,), 0.5), rtol=1e-5, atol=1e-6)


def test_legacy_disparity_guard_at_near_plane():
    d = legacy_disparity(torch.tensor([0.0, 0.5]))
    assert torch.isfinite(d).all()
    assert float(d[0]) == pytest.approx(1 / LEGACY_MIN_T_NDC / 5)


def test_schedule_is_a_function_of_the_step():
    assert phase_at(0, 10, dof=True) == PRETRAIN and phase_at(10, 10, dof=True) == JOINT
    assert phase_at(10_000, 10, dof=False) == PRETRAIN
    assert joint_step(15, 10) == 5 and joint_step(3, 10) == 0
    assert lr_at(250_000, base_lr=5e-4, decay_steps=250_000, decay_factor=0.1) == pytest.approx(5e-5)
    assert field_base_lr(11, 10, lr=5e-4, joint_lr=2e-4, dof=True) == 2e-4
    assert field_base_lr(9, 10, lr=5e-4, joint_lr=2e-4, dof=True) == 5e-4


def test_grid_search_recovers_a_known_lens():
    """Patches blurred with a known (K, focus) are explained best by that pair."""
    from dofnerf.ops.scatter import scatter_defocus

    g = torch.Generator().manual_seed(1)
    sharp = torch.rand(3, 16, 16, 3, generator=g)
    disparity = torch.linspace(0.2, 1.0, 16)[None, None, :].expand(3, 16, 16).contiguous()
    K_c, F_c = candidate_grid(disparity, 16, num_K=6, num_focus=5)
    true_K, true_F = float(K_c[3]), float(F_c[1])
    observed = scatter_defocus(sharp, true_K * (disparity - true_F), gamma=2.0)
    K, focus, table = grid_search_lens(sharp, disparity, observed, K_c, F_c, gamma=2.0)
    assert (K, focus) == (pytest.approx(true_K), pytest.approx(true_F))
    assert table.shape == (6, 5) and float(table.min()) < 1e-12


def test_candidate_grid_on_a_flat_patch_is_finite():
    K, focus = candidate_grid(torch.full((2, 8, 8), 0.4), 8)
    assert torch.isfinite(K).all() and torch.isfinite(focus).all()
    assert float(K.max()) == pytest.approx(0.25 * 8 / MIN_DISPARITY_RANGE)


def test_focus_candidates_at_infinity_are_clamped_positive():
    from dofnerf.dof.init import MIN_FOCUS_DISPARITY_CANDIDATE

    _, focus = candidate_grid(torch.zeros(2, 8, 8), 8)
    assert float(focus.min()) == pytest.approx(MIN_FOCUS_DISPARITY_CANDIDATE)
