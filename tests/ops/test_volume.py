"""Volume-rendering ops against float64 references / closed forms, and their hard cases."""

import math

import pytest
import torch

from dofnerf.ops import volume as V

D64 = torch.float64


def _rand(*shape, lo=0.0, hi=1.0, seed=0, dtype=D64):
    g = torch.Generator().manual_seed(seed)
    return lo + (hi - lo) * torch.rand(*shape, generator=g, dtype=dtype)


# -- density activations ----------------------------------------------------------------------------


def test_activations_match_closed_forms():
    x = torch.linspace(-5, 5, 41, dtype=D64).reshape(1, -1)
    assert torch.equal(V.activate_density(x, "relu"), x.clamp(min=0))
    torch.testing.assert_close(V.activate_density(x, "softplus"), torch.log1p(torch.exp(x)))
    torch.testing.assert_close(V.activate_density(x, "trunc_exp"), torch.exp(x))
    assert set(V.DENSITY_ACTIVATIONS) == {"relu", "softplus", "trunc_exp"}


def test_unknown_activation_names_the_choices():
    with pytest.raises(ValueError, match="trunc_exp"):
        V.activate_density(torch.zeros(1, 1), "exp")


def test_trunc_exp_gradcheck_below_clamp():
    x = _rand(3, 4, lo=-3, hi=3).requires_grad_()
    assert torch.autograd.gradcheck(V.trunc_exp, (x,))


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_trunc_exp_no_overflow_and_bounded_grad(dtype):
    # Hard case of TRUNC_EXP_MAX_INPUT: plain exp overflows to inf (float32 above 88.7).
    x = torch.tensor([[0.0, 50.0, 100.0, 1e4]], dtype=dtype, requires_grad=True)
    assert torch.isinf(torch.exp(x.detach().float())).any()
    y = V.trunc_exp(x)
    assert torch.isfinite(y).all()
    cap = math.exp(V.TRUNC_EXP_MAX_INPUT)
    assert float(y.detach()[0, -1]) == pytest.approx(cap, rel=1e-2)
    y.sum().backward()
    assert torch.isfinite(x.grad).all()
    assert float(x.grad.max()) <= cap * 1.01
    assert float(x.grad[0, -1]) > 0  # bounded, not zero: an over-dense sample can still come back


def test_trunc_exp_far_negative_is_zero_not_nan():
    x = torch.tensor([[-1e4, -100.0]], requires_grad=True)
    y = V.trunc_exp(x)
    y.sum().backward()
    assert float(y.detach().max()) < 1e-40 and (y >= 0).all() and torch.isfinite(x.grad).all()


# -- deltas -----------------------------------------------------------------------------------------


def test_sample_deltas_closed_form():
    t = torch.tensor([[0.0, 0.25, 0.5, 0.75], [0.1, 0.2, 0.4, 0.8]], dtype=D64)
    far = torch.tensor([1.0, 0.9], dtype=D64)
    d = V.sample_deltas(t, far)
    expect = torch.tensor([[0.25, 0.25, 0.25, 0.25], [0.1, 0.2, 0.4, 0.1]], dtype=D64)
    torch.testing.assert_close(d, expect)
    norm = torch.tensor([2.0, 3.0], dtype=D64)
    torch.testing.assert_close(V.sample_deltas(t, far, norm), expect * norm[:, None])


def test_sample_deltas_last_interval_is_finite():
    # Not NeRF's 1e10: the last interval ends at the far bound, so a weakly dense last sample is not opaque.
    t = torch.linspace(0, 1, 8, dtype=D64)[None]
    d = V.sample_deltas(t, torch.ones(1, dtype=D64))
    assert float(d[0, -1]) == 0.0  # the last sample sits on the far plane
    t = torch.linspace(0, 0.9, 8, dtype=D64)[None]
    d = V.sample_deltas(t, torch.ones(1, dtype=D64))
    assert float(d[0, -1]) == pytest.approx(0.1)
    alpha = V.alpha_from_density(torch.full_like(t, 0.1), d)
    assert float(alpha[0, -1]) < 0.02


def test_sample_deltas_min_delta_guards_unsorted_rounding():
    # Hard case of MIN_DELTA: t a rounding error out of order, last sample past t_far.
    t = torch.tensor([[0.5, 0.5 - 1e-7, 0.7]])
    d = V.sample_deltas(t, torch.tensor([0.7 - 1e-7]))
    assert (d >= V.MIN_DELTA).all()
    alpha = V.alpha_from_density(torch.full_like(t, 10.0), d)
    assert (alpha >= 0).all()


def test_sample_deltas_checks_shapes():
    with pytest.raises(ValueError, match="t_far"):
        V.sample_deltas(torch.zeros(2, 3), torch.zeros(3))


# -- alpha, weights ---------------------------------------------------------------------------------


def test_alpha_closed_form_and_small_values():
    sigma = _rand(4, 6, hi=5.0)
    delta = _rand(4, 6, hi=0.5, seed=1)
    torch.testing.assert_close(V.alpha_from_density(sigma, delta), 1 - torch.exp(-sigma * delta))
    # expm1 keeps digits where 1 - exp(x) cancels in float32.
    tiny = V.alpha_from_density(torch.full((1, 1), 1e-9), torch.ones(1, 1))
    assert float(tiny) == pytest.approx(1e-9, rel=1e-5)


def test_weights_match_literal_cumprod_float64():
    alpha = _rand(16, 32, hi=0.999)
    w, T = V.weights_from_alpha(alpha)
    w_ref, T_ref = V.weights_from_alpha_reference(alpha)
    torch.testing.assert_close(T, T_ref, rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(w, w_ref, rtol=1e-12, atol=1e-14)
    # Literal cumprod form, as NeRF writes it.
    T_cp = torch.cumprod(torch.cat([torch.ones(16, 1, dtype=D64), 1 - alpha[:, :-1]], -1), -1)
    torch.testing.assert_close(T, T_cp, rtol=1e-12, atol=1e-14)
    # Telescoping: acc = 1 - T_S.
    torch.testing.assert_close(V.accumulation(w), 1 - T_ref[:, -1] * (1 - alpha[:, -1]))


def test_weights_gradcheck():
    alpha = _rand(3, 5, hi=0.9).requires_grad_()
    assert torch.autograd.gradcheck(lambda a: V.weights_from_alpha(a)[0], (alpha,))


@pytest.mark.parametrize("dtype", [torch.float32, D64])
def test_opaque_sample_alpha_max_gap(dtype):
    # Hard case of ALPHA_MAX_GAP: alpha = 1 exactly (huge density) -> log1p(-1) = -inf.
    sigma = torch.tensor([[0.5, 1e30, 0.5, 2.0]], dtype=dtype, requires_grad=True)
    delta = torch.full((1, 4), 0.25, dtype=dtype)
    alpha = V.alpha_from_density(sigma, delta)
    assert float(alpha.detach()[0, 1]) == 1.0
    # Without the clamp, log space gives a NaN gradient here.
    a_naive = alpha.detach().clone().requires_grad_()
    torch.exp(torch.cumsum(torch.log1p(-a_naive), -1)).sum().backward()
    assert not torch.isfinite(a_naive.grad).all()
    w, T = V.weights_from_alpha(alpha)
    assert torch.isfinite(w).all() and torch.isfinite(T).all()
    assert float(T.detach()[0, 2]) <= 2 * V.ALPHA_MAX_GAP  # nothing (to 1e-6) behind the opaque sample
    assert float(V.accumulation(w).detach()) <= 1.0 + 1e-6
    (w.sum() + (w * torch.arange(4, dtype=dtype)).sum()).backward()
    assert torch.isfinite(sigma.grad).all()


def test_empty_space_weights_zero_grads_finite():
    sigma = torch.zeros(2, 8, requires_grad=True)
    t = torch.linspace(0, 1, 8).expand(2, 8)
    far = torch.ones(2)
    w, T = V.weights_from_alpha(V.alpha_from_density(sigma, V.sample_deltas(t, far)))
    assert torch.equal(w, torch.zeros_like(w)) and torch.equal(T, torch.ones_like(T))
    depth = V.expected_t(w, t, far)
    torch.testing.assert_close(depth, far)
    disp = V.ndc_disparity(depth, 1.0)
    (V.composite(torch.rand(2, 8, 3), w).sum() + disp.sum() + depth.sum()).backward()
    assert torch.isfinite(sigma.grad).all()


# -- composite, accumulation, expected t ------------------------------------------------------------


def test_composite_and_accumulation_reference():
    w = _rand(5, 7, hi=0.2)
    v = _rand(5, 7, 3, seed=2)
    ref = torch.stack([sum(w[n, i] * v[n, i] for i in range(7)) for n in range(5)])
    torch.testing.assert_close(V.composite(v, w), ref)
    torch.testing.assert_close(V.accumulation(w), w.sum(-1))


def test_composite_is_not_normalised():
    w = torch.full((1, 4), 0.1, dtype=D64)
    v = torch.ones(1, 4, 3, dtype=D64)
    torch.testing.assert_close(V.composite(v, w), torch.full((1, 3), 0.4, dtype=D64))


def test_expected_t_closed_form_and_paper_agreement_at_full_acc():
    t = torch.tensor([[0.2, 0.4, 0.6]], dtype=D64)
    far = torch.tensor([1.0], dtype=D64)
    w = torch.tensor([[0.1, 0.2, 0.3]], dtype=D64)  # acc = 0.6
    assert float(V.expected_t(w, t, far)) == pytest.approx(0.02 + 0.08 + 0.18 + 0.4 * 1.0)
    w_full = torch.tensor([[0.25, 0.5, 0.25]], dtype=D64)  # acc = 1: equals sum(w t) / sum(w)
    paper = (w_full * t).sum(-1) / w_full.sum(-1)
    torch.testing.assert_close(V.expected_t(w_full, t, far), paper)


def test_expected_t_gradcheck():
    w = _rand(2, 4, hi=0.2).requires_grad_()
    t = _rand(2, 4, seed=3).sort(-1).values.requires_grad_()
    far = torch.ones(2, dtype=D64)
    assert torch.autograd.gradcheck(lambda a, b: V.expected_t(a, b, far), (w, t))


# -- disparity --------------------------------------------------------------------------------------


def test_ndc_disparity_matches_metric_inverse_depth():
    # NeRF's NDC: a point at camera depth z (> near) has t_ndc = 1 - near / z.
    near = 0.8
    z = torch.tensor([0.8, 1.0, 2.5, 10.0, 1e6], dtype=D64)
    t_ndc = 1 - near / z
    torch.testing.assert_close(V.ndc_disparity(t_ndc, near), 1 / z)


def test_ndc_disparity_clamped_past_far_plane():
    # Hard case of NDC_MIN_DISPARITY: t a rounding error above 1.
    d = V.ndc_disparity(torch.tensor([1.0 + 1e-6, 1.0, 0.5]), 2.0)
    assert float(d[0]) == V.NDC_MIN_DISPARITY and float(d[1]) == 0.0 and float(d[2]) == 0.25
    with pytest.raises(ValueError):
        V.ndc_disparity(torch.zeros(1), 0.0)


def test_metric_disparity_guard():
    z = torch.tensor([0.0, 1e-9, 2.0], requires_grad=True)
    d = V.metric_disparity(z)
    assert torch.isfinite(d).all()
    assert float(d.detach()[0]) == pytest.approx(1 / V.METRIC_MIN_DEPTH)
    assert float(d.detach()[2]) == 0.5
    d.sum().backward()
    assert torch.isfinite(z.grad).all()


def test_distortion_loss_equals_the_double_sum():
    g = torch.Generator().manual_seed(3)
    edges = torch.sort(torch.rand(5, 13, generator=g, dtype=torch.float64), dim=-1).values
    weights = torch.rand(5, 12, generator=g, dtype=torch.float64)
    weights = weights / weights.sum(-1, keepdim=True) * torch.rand(5, 1, generator=g, dtype=torch.float64)
    torch.testing.assert_close(V.distortion_loss(weights, edges), V.distortion_loss_reference(weights, edges))


def test_distortion_loss_prefers_one_surface_to_a_cloud():
    edges = torch.linspace(0.0, 1.0, 9, dtype=torch.float64)[None]
    surface = torch.zeros(1, 8, dtype=torch.float64)
    surface[0, 3] = 1.0
    cloud = torch.full((1, 8), 1.0 / 8, dtype=torch.float64)
    assert float(V.distortion_loss(surface, edges)) == pytest.approx(1.0 / 8 / 3)  # one interval: w^2 dt / 3
    assert float(V.distortion_loss(cloud, edges)) > 5 * float(V.distortion_loss(surface, edges))
    assert float(V.distortion_loss(torch.zeros(1, 8, dtype=torch.float64), edges)) == 0.0  # empty ray


def test_distortion_loss_rejects_mismatched_edges():
    with pytest.raises(ValueError, match="s_edges"):
        V.distortion_loss(torch.ones(2, 4), torch.ones(2, 4))
