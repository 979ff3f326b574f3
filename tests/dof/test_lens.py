"""Lens parameters: smooth positive parametrisation, frozen flags, schedule, data-driven init."""

from __future__ import annotations

import math

import pytest
import torch

from dofnerf.dof.init import MIN_DISPARITY_RANGE, candidate_grid, grid_search_lens, pair_max_radius
from dofnerf.dof.lens import SOFTPLUS_INVERSE_MIN, LensParams, inverse_softplus
from dofnerf.dof.schedule import JOINT, PRETRAIN, field_base_lr, joint_step, joint_warmup_factor, lr_at, phase_at
from dofnerf.dof.units import LEGACY_MIN_T_NDC, legacy_disparity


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


def _pushed_to_zero(K, raw: torch.Tensor, steps: int = 100, lr: float = 0.05) -> float:
    """Drive ``K(raw)`` down by ``steps`` sign-gradient steps of ``lr`` on ``raw`` (Adam's step size at
    the cpu profile's lens.lr), minimising K itself; returns the last gradient of raw."""
    grad = float("nan")
    for _ in range(steps):
        raw.grad = None
        K(raw).sum().backward()
        grad = float(raw.grad)
        with torch.no_grad():
            raw -= lr * raw.grad.sign()
    return grad


@pytest.mark.parametrize("aperture_param", ["softplus", "log"])
def test_lens_pushed_towards_zero_keeps_a_gradient(aperture_param):
    """An aperture driven towards zero (100 steps of 0.05 on its raw value, minimising K: raw falls by
    5, K by about e^5) stays finite and positive and keeps a non-zero gradient, so it can grow again;
    the released code's relu(x) + 1e-5 dies there (the same push on it ends with a zero gradient)."""
    lens = LensParams(1, init_K=1e-4, aperture_param=aperture_param)
    grad = _pushed_to_zero(lambda raw: lens.K(), lens.raw_K)
    K = float(lens.K().detach())
    assert math.isfinite(K) and 0 < K < 1e-4 * math.exp(-4) and grad > 0
    relu_raw = torch.tensor([1e-4], requires_grad=True)
    assert _pushed_to_zero(lambda raw: torch.relu(raw) + 1e-5, relu_raw) == 0.0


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


def test_joint_warmup_ramps_the_field_rate_from_the_switch():
    """The ramp starts at the switch (1 / W at the first joint step), reaches the scheduled rate after W
    joint steps, and leaves the pretrain phase, the baseline and W = 0 alone."""
    rate = lambda step, **kw: field_base_lr(step, 10, lr=5e-4, joint_lr=2e-4, dof=kw.get("dof", True),
                                            warmup_steps=kw.get("w", 4))
    assert [rate(s) for s in (9, 10, 11, 13, 14, 500)] == pytest.approx([5e-4, 0.5e-4, 1e-4, 2e-4, 2e-4, 2e-4])
    assert rate(12, w=0) == 2e-4 and rate(12, dof=False) == 5e-4
    # a joint step on rays of in-focus images keeps the pretraining rate
    assert field_base_lr(12, 10, lr=5e-4, joint_lr=2e-4, dof=True, warmup_steps=4, patch_step=False) == 5e-4
    assert joint_warmup_factor(10, 10, warmup_steps=1, dof=True) == 1.0
    assert [joint_warmup_factor(s, 0, warmup_steps=3, dof=True) for s in range(4)] == pytest.approx([1 / 3, 2 / 3, 1, 1])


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


def test_grid_search_in_radius_order_equals_pair_by_pair():
    """Chunks sorted by reach give the table of one scatter call per pair (the slow reference), on
    patches whose far outliers make some pairs' windows much larger than others'."""
    g = torch.Generator().manual_seed(2)
    sharp = torch.rand(4, 16, 16, 3, generator=g)
    disparity = 0.3 + 0.3 * torch.rand(4, 16, 16, generator=g)
    disparity[0, :2] = 0.02
    observed = torch.rand(4, 16, 16, 3, generator=g)
    K_c, F_c = candidate_grid(disparity, 16, num_K=6, num_focus=5)
    *_, reference = grid_search_lens(sharp, disparity, observed, K_c, F_c, gamma=2.0, chunk=1)
    for chunk in (3, 8, 30):
        *_, table = grid_search_lens(sharp, disparity, observed, K_c, F_c, gamma=2.0, chunk=chunk)
        torch.testing.assert_close(table, reference, rtol=1e-6, atol=0.0)


def test_pair_max_radius_is_the_largest_radius_over_the_disparities():
    disparity = torch.tensor([[0.1, 0.5], [0.9, 0.3]])
    pairs = torch.tensor([[2.0, 0.2], [1.0, 0.9], [0.0, 0.5]])
    brute = (pairs[:, 0, None] * (disparity.flatten()[None] - pairs[:, 1, None])).abs().max(dim=1).values
    torch.testing.assert_close(pair_max_radius(disparity, pairs), brute)


def test_candidate_grid_on_a_flat_patch_is_finite():
    K, focus = candidate_grid(torch.full((2, 8, 8), 0.4), 8)
    assert torch.isfinite(K).all() and torch.isfinite(focus).all()
    assert float(K.max()) == pytest.approx(0.25 * 8 / MIN_DISPARITY_RANGE)


def test_focus_candidates_at_infinity_are_clamped_positive():
    from dofnerf.dof.init import MIN_FOCUS_DISPARITY_CANDIDATE

    _, focus = candidate_grid(torch.zeros(2, 8, 8), 8)
    assert float(focus.min()) == pytest.approx(MIN_FOCUS_DISPARITY_CANDIDATE)


# --------------------------------------------------------------------------------------------------
# log parametrisation of K, in-focus preference and refinement of the data init

from dofnerf.dof.init import prefer_in_focus, refined_K_candidates  # noqa: E402
from dofnerf.dof.lens import LOG_PARAM_MIN_K  # noqa: E402


def test_log_parametrisation_round_trip_and_zero_guard():
    values = torch.tensor([0.0, 0.3, 4.0, 18.0, 250.0])
    lens = LensParams(5, init_K=values, aperture_param="log")
    expected = values.clamp_min(LOG_PARAM_MIN_K)
    torch.testing.assert_close(lens.K(), expected, rtol=1e-5, atol=0.0)
    assert torch.isfinite(lens.raw_K).all()  # K = 0 stored as LOG_PARAM_MIN_K, not log(0) = -inf
    lens.K()[0].backward()
    assert float(lens.raw_K.grad[0]) > 0  # a K at the guard can still grow
    legacy = LensParams(2, init_K=torch.tensor([5.0, 20.0]), aperture_param="log", k_factor=10.0)
    torch.testing.assert_close(legacy.K(), torch.tensor([5.0, 20.0]), rtol=1e-5, atol=0.0)
    legacy.set_values(torch.tensor([1]), K=torch.tensor([7.0]))
    assert float(legacy.K()[1].detach()) == pytest.approx(7.0, rel=1e-5)
    with pytest.raises(ValueError, match="aperture_param"):
        LensParams(1, aperture_param="tanh")


@pytest.mark.parametrize("start", [2.0, 200.0])
def test_log_parametrisation_steps_are_relative_to_K(start):
    """One Adam step (lr 0.05) moves K by about 5% of its value whatever its scale; under softplus it
    moves K by about 0.05 in absolute terms (the reason log is the default in physical units)."""
    moves = {}
    for param in ("log", "softplus"):
        lens = LensParams(1, init_K=start, aperture_param=param)
        optimiser = torch.optim.Adam(lens.param_groups()["lens"], lr=0.05)
        (-lens.K().sum()).backward()  # a loss that wants K larger
        optimiser.step()
        moves[param] = float(lens.K()[0].detach()) - start
    assert moves["log"] == pytest.approx(start * (torch.e**0.05 - 1), rel=1e-3)
    slope = float(torch.sigmoid(inverse_softplus(torch.tensor(start))))  # dK/draw of softplus
    assert moves["softplus"] == pytest.approx(0.05 * slope, rel=0.02)  # absolute: <= 0.05 at any K


def test_prefer_in_focus_picks_sharp_within_tolerance_only():
    K_c = torch.tensor([0.0, 1.0, 2.0])
    F_c = torch.tensor([0.2, 0.5])
    table = torch.tensor([[1.04, 1.04], [1.00, 1.10], [1.20, 1.30]], dtype=torch.float64)
    assert prefer_in_focus(table, K_c, F_c, tolerance=0.0) == (1.0, pytest.approx(0.2))
    assert prefer_in_focus(table, K_c, F_c, tolerance=0.05)[0] == 0.0  # 1.04 <= 1.00 * 1.05
    assert prefer_in_focus(table, K_c, F_c, tolerance=0.03)[0] == 1.0  # 1.04 >  1.00 * 1.03
    blurred = torch.tensor([[2.0, 2.0], [1.0, 1.1], [1.2, 1.3]], dtype=torch.float64)
    assert prefer_in_focus(blurred, K_c, F_c, tolerance=0.5)[0] == 1.0  # blur explains it far better


def test_refined_K_candidates_bracket_the_first_pass():
    fine = refined_K_candidates(8.0, octaves=1.0, count=9)
    assert fine.shape == (9,)
    torch.testing.assert_close(fine[[0, 4, 8]], torch.tensor([8.0 / 2**0.5, 8.0, 8.0 * 2**0.5]))
    ratios = fine[1:] / fine[:-1]
    torch.testing.assert_close(ratios, torch.full((8,), 2 ** (1 / 8)))


def test_refined_focus_candidates_span_the_neighbouring_coarse_steps():
    from dofnerf.dof.init import MIN_FOCUS_DISPARITY_CANDIDATE, refined_focus_candidates

    coarse = torch.tensor([0.1, 0.2, 0.3, 0.5, 0.65])
    inner = refined_focus_candidates(0.3, coarse, count=9)
    torch.testing.assert_close(inner[[0, -1]], torch.tensor([0.2, 0.5]))
    edge = refined_focus_candidates(0.65, coarse, count=9)  # best at the top edge: one step beyond
    torch.testing.assert_close(edge[[0, -1]], torch.tensor([0.5, 0.8]))
    low = refined_focus_candidates(0.1, coarse, count=9)  # clamped at the smallest focus candidate
    assert float(low.min()) == pytest.approx(MIN_FOCUS_DISPARITY_CANDIDATE) and float(low.max()) == pytest.approx(0.2)
