"""Stratified and hierarchical sampling against references and on their hard cases."""

import pytest
import torch

from dofnerf.ops import sampling as S

D64 = torch.float64


def test_midpoints():
    t = torch.tensor([[0.0, 1.0, 3.0]])
    assert torch.equal(S.midpoints(t), torch.tensor([[0.5, 2.0]]))


def test_stratified_deterministic_is_linspace():
    near, far = torch.tensor([0.0, 2.0], dtype=D64), torch.tensor([1.0, 6.0], dtype=D64)
    t = S.stratified_t(near, far, 5, perturb=False)
    torch.testing.assert_close(t[0], torch.linspace(0, 1, 5, dtype=D64))
    torch.testing.assert_close(t[1], torch.linspace(2, 6, 5, dtype=D64))
    assert t.dtype == D64


def test_stratified_perturbed_sorted_in_strata_and_seeded():
    near, far = torch.full((64,), 0.5), torch.full((64,), 2.5)
    g = torch.Generator().manual_seed(1)
    t = S.stratified_t(near, far, 16, perturb=True, generator=g)
    assert (t[:, 1:] >= t[:, :-1]).all() and (t >= 0.5).all() and (t <= 2.5).all()
    base = S.stratified_t(near, far, 16, perturb=False)
    mids = S.midpoints(base)
    assert (t[:, 1:] >= mids).all() and (t[:, :-1] <= mids).all()  # each sample in its own stratum
    g2 = torch.Generator().manual_seed(1)
    assert torch.equal(t, S.stratified_t(near, far, 16, perturb=True, generator=g2))
    # Jitter is uniform within strata: the mean offset from the deterministic grid of interior strata ~ 0.
    assert float((t - base)[:, 1:-1].mean()).__abs__() < 0.01


def test_stratified_lindisp_linear_in_inverse_t():
    near, far = torch.tensor([1.0], dtype=D64), torch.tensor([4.0], dtype=D64)
    t = S.stratified_t(near, far, 7, perturb=False, lindisp=True)
    torch.testing.assert_close(1 / t[0], torch.linspace(1.0, 0.25, 7, dtype=D64))


def test_stratified_lindisp_zero_near_is_finite():
    # Hard case of LINDISP_MIN_BOUND: NDC near = 0 -> 1 / 0.
    t = S.stratified_t(torch.zeros(2), torch.ones(2), 8, perturb=True, lindisp=True)
    assert torch.isfinite(t).all() and (t[:, 1:] >= t[:, :-1]).all()
    assert float(t.min()) >= S.LINDISP_MIN_BOUND * 0.99


def _u_grid(n, k, dtype=D64):
    return torch.linspace(0, 1, k, dtype=dtype).expand(n, k)


def test_sample_pdf_matches_reference_deterministic_and_random():
    g = torch.Generator().manual_seed(0)
    bins = torch.rand(6, 9, generator=g, dtype=D64).cumsum(-1)
    weights = torch.rand(6, 8, generator=g, dtype=D64) * (torch.rand(6, 8, generator=g, dtype=D64) > 0.3)
    fast = S.sample_pdf(bins, weights, 11, deterministic=True)
    torch.testing.assert_close(fast, S.sample_pdf_reference(bins, weights, _u_grid(6, 11)))
    g1 = torch.Generator().manual_seed(5)
    fast_r = S.sample_pdf(bins, weights, 13, deterministic=False, generator=g1)
    u = torch.rand((6, 13), generator=torch.Generator().manual_seed(5), dtype=D64)
    torch.testing.assert_close(fast_r, S.sample_pdf_reference(bins, weights, u))


def test_sample_pdf_follows_the_weights():
    bins = torch.linspace(0, 1, 5).expand(1, 5)
    weights = torch.tensor([[0.0, 1.0, 0.0, 0.0]])
    t = S.sample_pdf(bins, weights, 1000, deterministic=False, generator=torch.Generator().manual_seed(0))
    frac_in_bin1 = float(((t >= 0.25) & (t <= 0.5)).float().mean())
    assert frac_in_bin1 > 0.99


def test_sample_pdf_all_zero_weights_uniform():
    # Hard case of PDF_WEIGHT_EPS: all-zero weights (ray through empty space) -> 0 / 0 without it.
    bins = torch.linspace(0.2, 0.8, 33).expand(4, 33)
    weights = torch.zeros(4, 32)
    t = S.sample_pdf(bins, weights, 4000, deterministic=False, generator=torch.Generator().manual_seed(0))
    assert torch.isfinite(t).all() and (t >= 0.2).all() and (t <= 0.8).all()
    hist = torch.histc(t.flatten(), bins=6, min=0.2, max=0.8) / t.numel()
    assert (hist - 1 / 6).abs().max() < 0.02
    td = S.sample_pdf(bins, weights, 7, deterministic=True)
    torch.testing.assert_close(td[0], torch.linspace(0.2, 0.8, 7), atol=1e-6, rtol=0)


def test_sample_pdf_flat_cdf_float32_is_finite():
    # Hard case of CDF_MIN_STEP: one dominant weight makes the float32 CDF exactly flat elsewhere.
    bins = torch.linspace(0, 1, 9).expand(2, 9).contiguous()
    weights = torch.zeros(2, 8)
    weights[:, 3] = 1e9
    cdf = torch.cumsum((weights + S.PDF_WEIGHT_EPS) / (weights + S.PDF_WEIGHT_EPS).sum(-1, keepdim=True), -1)
    assert (cdf[:, 4:] - cdf[:, 3:-1] == 0).any()  # the 0 / 0 the guard is for
    t = S.sample_pdf(bins, weights, 64, deterministic=True)
    assert torch.isfinite(t).all() and (t >= 0).all() and (t <= 1).all()
    t = S.sample_pdf(bins, weights, 64, deterministic=False)
    assert torch.isfinite(t).all()
    assert float(((t >= 0.375) & (t <= 0.5)).float().mean()) > 0.95


def test_sample_pdf_deterministic_is_sorted_and_within_bins():
    g = torch.Generator().manual_seed(3)
    bins = torch.rand(10, 17, generator=g).cumsum(-1)
    weights = torch.rand(10, 16, generator=g) ** 4
    t = S.sample_pdf(bins, weights, 32, deterministic=True)
    assert (t[:, 1:] >= t[:, :-1]).all()
    assert (t >= bins[:, :1]).all() and (t <= bins[:, -1:]).all()


def test_sample_pdf_checks_shapes():
    with pytest.raises(ValueError, match="one more column"):
        S.sample_pdf(torch.zeros(2, 4), torch.zeros(2, 4), 3, deterministic=True)
