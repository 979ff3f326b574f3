"""LazyAdam: plain Adam where every entry gets a gradient, frozen entries where it does not, and the
slow element-by-element reference agrees with the step. Every test runs on both of its paths: Python
floats for small CPU parameters, tensor operations otherwise."""

from __future__ import annotations

import pytest
import torch

import dofnerf.dof.lazy_adam as lazy_adam
from dofnerf.dof.lazy_adam import LazyAdam, lazy_adam_step_reference


@pytest.fixture(autouse=True, params=["scalar", "tensor"])
def step_path(request, monkeypatch):
    if request.param == "tensor":
        monkeypatch.setattr(lazy_adam, "SCALAR_PATH_MAX_ENTRIES", 0)
    return request.param


def test_both_paths_agree_on_a_long_sparse_run(monkeypatch):
    results = []
    for limit in (lazy_adam.SCALAR_PATH_MAX_ENTRIES, 0):
        monkeypatch.setattr(lazy_adam, "SCALAR_PATH_MAX_ENTRIES", limit)
        g = torch.Generator().manual_seed(4)
        p = torch.nn.Parameter(torch.randn(2, 12, generator=g))
        opt = LazyAdam([p], lr=0.05)
        for step in range(200):
            p.grad = torch.randn(2, 12, generator=g) * (torch.rand(2, 12, generator=g) < 0.2)
            opt.step()
        results.append((p.detach().clone(), {k: v.clone() for k, v in opt.state[p].items()}))
    # float64 Python arithmetic against float32 tensor arithmetic: apart by rounding after 200 steps
    torch.testing.assert_close(results[0][0], results[1][0], rtol=1e-4, atol=2e-5)
    for key in ("step", "exp_avg", "exp_avg_sq"):
        torch.testing.assert_close(results[0][1][key], results[1][1][key], rtol=1e-4, atol=1e-7)


def test_dense_gradients_follow_plain_adam():
    g = torch.Generator().manual_seed(0)
    a = torch.nn.Parameter(torch.randn(5, generator=g))
    b = torch.nn.Parameter(a.detach().clone())
    adam, lazy = torch.optim.Adam([a], lr=0.05), LazyAdam([b], lr=0.05)
    for _ in range(20):
        grad = torch.randn(5, generator=g)
        a.grad, b.grad = grad.clone(), grad.clone()
        adam.step()
        lazy.step()
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_matches_the_reference_on_sparse_gradients():
    g = torch.Generator().manual_seed(1)
    p = torch.nn.Parameter(torch.randn(6, generator=g))
    ref = p.detach().clone()
    m, v, n = torch.zeros(6), torch.zeros(6), torch.zeros(6)
    opt = LazyAdam([p], lr=0.1, betas=(0.8, 0.99), eps=1e-6)
    for step in range(15):
        grad = torch.randn(6, generator=g) * (torch.arange(6) % 3 == step % 3)  # a third of the entries per step
        p.grad = grad.clone()
        opt.step()
        lazy_adam_step_reference(ref, grad, m, v, n, lr=0.1, beta1=0.8, beta2=0.99, eps=1e-6)
    torch.testing.assert_close(p.detach(), ref, rtol=1e-5, atol=1e-6)


def test_an_entry_drawn_one_step_in_n_moves_by_lr_not_sqrt_n_lr():
    """The reason for it: one entry of 21 gets a constant gradient on its own steps (as an image's
    focus does); Adam moves it several times lr per gradient, LazyAdam by lr."""
    N, draws, lr = 21, 30, 0.01
    moves = {}
    for name, cls in (("adam", torch.optim.Adam), ("lazy", LazyAdam)):
        p = torch.nn.Parameter(torch.zeros(N))
        opt = cls([p], lr=lr)
        for step in range(N * draws):
            grad = torch.zeros(N)
            grad[step % N] = 1.0
            p.grad = grad
            opt.step()
        moves[name] = float(-p.detach()[0]) / draws  # movement per gradient of entry 0
    assert moves["lazy"] == pytest.approx(lr, rel=1e-3)
    assert moves["adam"] > 3 * lr


def test_entries_without_gradient_keep_value_and_moments():
    p = torch.nn.Parameter(torch.tensor([1.0, 2.0]))
    opt = LazyAdam([p], lr=0.1)
    p.grad = torch.tensor([1.0, 0.0])
    opt.step()
    assert float(p.detach()[1]) == 2.0 and float(opt.state[p]["step"][1]) == 0 and float(opt.state[p]["exp_avg"][1]) == 0
    with pytest.raises(ValueError, match="LazyAdam"):
        LazyAdam([p], lr=-1.0)
