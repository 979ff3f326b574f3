"""scatter_defocus against the literal float64 Algorithm 1, gradients, hard cases, errors, reach.

Every test runs on both backends (the torch path and the compiled kernel, through ``DOFNERF_SCATTER``),
except those about the torch path's own internals (chunking, the CUDA loop, its cached constants); the
kernel's own tests (threads, bands, build and fallback) are in test_scatter_native.py.
"""

import math

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dofnerf.ops.scatter as scatter_mod
from dofnerf.ops.optics import polygon_aperture_factor
from dofnerf.ops.scatter import (
    RADIUS_SQ_OFFSET,
    ROOT_MIN_RADIANCE,
    scatter_defocus,
    scatter_defocus_simple,
    scatter_reach,
    zero_radius_leak,
)
from dofnerf.ops.scatter_native import native_available, native_status
from dofnerf.ops.scatter_reference import scatter_defocus_reference

F64 = torch.float64

TORCH_PATH_INTERNALS = {
    "test_chunked_classes_give_identical_bits",
    "test_plain_loop_path_gives_identical_bits",
    "test_chunked_backward_recomputes_weights_exactly",
    "test_plan_constants_are_built_once_per_reach_and_left_unchanged",
}


def pytest_generate_tests(metafunc):
    if "scatter_backend" in metafunc.fixturenames:
        torch_only = metafunc.definition.originalname in TORCH_PATH_INTERNALS
        metafunc.parametrize("scatter_backend", ["torch"] if torch_only else ["torch", "native"], indirect=True)


@pytest.fixture(autouse=True)
def scatter_backend(request, monkeypatch):
    """The backend ``scatter_defocus`` runs on in this test (native: skipped without a C compiler)."""
    if request.param == "native" and not native_available():
        pytest.skip(native_status())
    monkeypatch.setenv("DOFNERF_SCATTER", request.param)
    return request.param


def _inputs(seed, B, H, W, C, max_r, dtype=F64, straddle=True, low=0.0):
    g = torch.Generator().manual_seed(seed)
    rad = low + (1 - low) * torch.rand(B, H, W, C, generator=g, dtype=F64)
    r = torch.rand(B, H, W, generator=g, dtype=F64) * max_r
    if straddle:  # a third of the radii sit on an integer, or within 1e-6 of one
        n = torch.randint(0, int(max_r) + 1, (B, H, W), generator=g).to(F64)
        jitter = torch.tensor([0.0, 1e-6, -1e-6], dtype=F64)[torch.randint(0, 3, (B, H, W), generator=g)]
        pick = torch.rand(B, H, W, generator=g) < 0.33
        r = torch.where(pick, (n + jitter).clamp_min(0), r)
    sign = torch.where(torch.rand(B, H, W, generator=g) < 0.5, -1.0, 1.0).to(F64)
    return rad.to(dtype), (r * sign).to(dtype)


@pytest.mark.parametrize("gamma", [1, 2, 4])
@pytest.mark.parametrize("blades,rotation", [(None, 0.0), (3, 0.0), (5, 0.4), (6, -1.0)])
def test_float64_matches_reference(gamma, blades, rotation):
    rad, S = _inputs(gamma * 10 + (blades or 0), 2, 7, 9, 3, max_r=4.5)
    got = scatter_defocus(rad, S, gamma=gamma, blades=blades, rotation=rotation)
    ref = scatter_defocus_reference(rad, S, gamma=gamma, blades=blades, rotation=rotation)
    assert got.dtype == F64 and got.shape == rad.shape
    torch.testing.assert_close(got, ref, rtol=0, atol=1e-10)
    simple = scatter_defocus_simple(rad, S, gamma=gamma, blades=blades, rotation=rotation)
    torch.testing.assert_close(simple, ref, rtol=0, atol=1e-10)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    B=st.integers(1, 2),
    H=st.integers(1, 9),
    W=st.integers(1, 9),
    C=st.sampled_from([1, 3]),
    max_r=st.floats(0.0, 6.0),
    gamma=st.sampled_from([1, 2, 4]),
    blades=st.sampled_from([None, None, 3, 5, 6, 8]),
    rotation=st.floats(-3.2, 3.2),
    dtype=st.sampled_from([torch.float32, F64]),
)
def test_random_inputs_match_reference(seed, B, H, W, C, max_r, gamma, blades, rotation, dtype):
    rad, S = _inputs(seed, B, H, W, C, max_r, dtype=dtype, low=0.02)
    got = scatter_defocus(rad, S, gamma=gamma, blades=blades, rotation=rotation)
    ref = scatter_defocus_reference(rad, S, gamma=gamma, blades=blades, rotation=rotation)
    assert got.dtype == dtype
    if dtype == F64:
        torch.testing.assert_close(got, ref, rtol=0, atol=1e-10)
    else:
        torch.testing.assert_close(got.to(F64), ref, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("blades", [None, 5])
@pytest.mark.parametrize("gamma", [1, 2])
def test_gradcheck_float64(blades, gamma):
    g = torch.Generator().manual_seed(3)
    rad = (0.1 + torch.rand(1, 3, 4, 2, generator=g, dtype=F64)).requires_grad_()
    # radii kept 0.1 px away from integers (the window edge) and from 0 (the |S| kink)
    n = torch.randint(0, 3, (1, 3, 4), generator=g).to(F64)
    u = 0.1 + 0.8 * torch.rand(1, 3, 4, generator=g, dtype=F64)
    S = ((n + u) * torch.where(torch.rand(1, 3, 4, generator=g) < 0.5, -1.0, 1.0)).requires_grad_()
    fn = lambda a, b: scatter_defocus(a, b, gamma=gamma, blades=blades, rotation=0.3)  # noqa: E731
    assert torch.autograd.gradcheck(fn, (rad, S), eps=1e-6, atol=1e-8, rtol=1e-6)


@pytest.mark.parametrize("blades", [None, 6])
def test_gradients_match_plain_autograd_near_integers(blades):
    rad, S = _inputs(11, 2, 6, 7, 3, max_r=3.5)
    outs = []
    for fn in (scatter_defocus, scatter_defocus_simple):
        a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()
        y = fn(a, b, gamma=2, blades=blades, rotation=0.2)
        (y * torch.linspace(0.1, 1, y.numel(), dtype=F64).reshape(y.shape)).sum().backward()
        outs.append((a.grad, b.grad))
    torch.testing.assert_close(outs[0][0], outs[1][0], rtol=0, atol=1e-10)
    torch.testing.assert_close(outs[0][1], outs[1][1], rtol=0, atol=1e-10)
    assert outs[0][1].abs().sum() > 0  # the polygon kernel has a gradient w.r.t. defocus too


def test_chunked_classes_give_identical_bits(monkeypatch):
    rad, S = _inputs(5, 1, 8, 8, 3, max_r=3.0, dtype=torch.float32)
    full = scatter_defocus(rad, S, gamma=2)
    monkeypatch.setattr(scatter_mod, "CHUNK_ELEMENTS", 1)  # one offset class per chunk
    chunked = scatter_defocus(rad, S, gamma=2)
    assert torch.equal(full, chunked)


def test_plain_loop_path_gives_identical_bits(monkeypatch):
    # the CUDA code path (python loop of in-place adds instead of foreach), exercised on the CPU
    rad, S = _inputs(12, 1, 9, 8, 3, max_r=4.0, dtype=torch.float32)
    runs = []
    for devices in (("cpu",), ()):
        monkeypatch.setattr(scatter_mod, "_FOREACH_DEVICES", devices)
        a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()
        y = scatter_defocus(a, b, gamma=2)
        y.square().sum().backward()
        runs.append((y.detach(), a.grad, b.grad))
    for x, y in zip(*runs):
        assert torch.equal(x, y)


@pytest.mark.parametrize("blades", [None, 5])
def test_chunked_backward_recomputes_weights_exactly(monkeypatch, blades):
    rad, S = _inputs(8, 2, 7, 6, 3, max_r=3.4)
    grads = []
    for chunk in (scatter_mod.CHUNK_ELEMENTS, 1):  # weights kept from the forward vs recomputed per chunk
        monkeypatch.setattr(scatter_mod, "CHUNK_ELEMENTS", chunk)
        a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()
        scatter_defocus(a, b, gamma=2, blades=blades, rotation=0.1).square().sum().backward()
        grads.append((a.grad, b.grad))
    torch.testing.assert_close(grads[0][0], grads[1][0], rtol=0, atol=1e-12)
    torch.testing.assert_close(grads[0][1], grads[1][1], rtol=0, atol=1e-12)


def test_deterministic_bits_forward_and_backward():
    rad, S = _inputs(9, 2, 12, 10, 3, max_r=5.0, dtype=torch.float32)
    results = []
    for _ in range(2):
        a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()
        y = scatter_defocus(a, b, gamma=2, blades=None)
        y.square().sum().backward()
        results.append((y.detach(), a.grad, b.grad))
    for x, y in zip(results[0], results[1]):
        assert torch.equal(x, y)


# ---------------------------------------------------------------- numerical hard cases


@pytest.mark.parametrize("gamma", [0.5, 1, 2, 4])
@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_black_radiance_is_finite(gamma, dtype):
    rad = torch.zeros(1, 5, 5, 3, dtype=dtype, requires_grad=True)
    S = torch.full((1, 5, 5), 1.7, dtype=dtype, requires_grad=True)
    y = scatter_defocus(rad, S, gamma=gamma)
    y.sum().backward()
    assert torch.isfinite(y).all() and torch.isfinite(rad.grad).all() and torch.isfinite(S.grad).all()
    if gamma == 1:
        assert (y == 0).all()
    else:  # the documented ROOT_MIN_RADIANCE floor, not 0 and not NaN
        assert torch.allclose(y, torch.full_like(y, ROOT_MIN_RADIANCE), rtol=1e-4)
    ref = scatter_defocus_reference(rad, S, gamma=gamma)
    torch.testing.assert_close(y.detach().to(F64), ref, rtol=1e-5, atol=1e-12)


def test_partly_black_radiance_gradient_finite_and_matches_reference():
    rad, S = _inputs(2, 1, 6, 6, 3, max_r=2.5)
    rad[0, :3] = 0.0  # exact zeros next to lit pixels
    a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()
    y = scatter_defocus(a, b, gamma=4)
    y.sum().backward()
    assert torch.isfinite(a.grad).all() and torch.isfinite(b.grad).all()
    torch.testing.assert_close(y.detach(), scatter_defocus_reference(rad, S, gamma=4), rtol=0, atol=1e-10)


def test_zero_radius_leak_is_documented_fraction():
    leak = zero_radius_leak()
    assert 0.0027 < leak < 0.0029
    rad = torch.zeros(1, 5, 5, 1, dtype=F64)
    rad[0, 2, 2, 0] = 1.0
    S = torch.zeros(1, 5, 5, dtype=F64, requires_grad=True)
    y = scatter_defocus(rad, S, gamma=1)
    assert float(y.detach()[0, 2, 2, 0]) == pytest.approx(1.0 - leak, rel=1e-12)  # not an identity
    y.sum().backward()
    assert torch.isfinite(S.grad).all()


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_radius_at_and_next_to_integer(n, dtype):
    rad, _ = _inputs(4, 1, 9, 9, 3, max_r=1.0, low=0.05)
    outs = []
    for r in (n - 1e-6, float(n), n + 1e-6):
        S = torch.full((1, 9, 9), r, dtype=F64)
        S[0, ::2, ::3] = 0.4  # mixed windows
        a, b = rad.to(dtype).requires_grad_(), S.to(dtype).requires_grad_()
        y = scatter_defocus(a, b, gamma=2)
        y.sum().backward()
        assert torch.isfinite(y).all() and torch.isfinite(a.grad).all() and torch.isfinite(b.grad).all()
        ref = scatter_defocus_reference(a, b, gamma=2)
        tol = dict(rtol=0, atol=1e-10) if dtype == F64 else dict(rtol=1e-5, atol=1e-7)
        torch.testing.assert_close(y.detach().to(F64), ref, **tol)
        outs.append(y.detach().to(F64))
    # crossing the integer adds a ring of weight <= e^-8 / (r^2 + 0.2): the jump stays tiny
    assert (outs[0] - outs[1]).abs().max() < 1e-3
    assert (outs[1] - outs[2]).abs().max() < 1e-5


def test_radius_larger_than_image(monkeypatch):
    seen = []
    real = scatter_mod._plan_for
    monkeypatch.setattr(scatter_mod, "_plan_for", lambda *a: seen.append(real(*a)[1:]) or real(*a))
    rad, _ = _inputs(6, 1, 5, 6, 3, max_r=1.0, low=0.1)
    S = torch.full((1, 5, 6), 50.3, dtype=F64)
    S[0, 0, 0] = -120.0
    a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()
    y = scatter_defocus(a, b, gamma=2)
    y.sum().backward()
    assert seen == [(4, 5)]  # offsets clipped to the image, not 121
    assert torch.isfinite(a.grad).all() and torch.isfinite(b.grad).all()
    torch.testing.assert_close(y.detach(), scatter_defocus_reference(rad, S, gamma=2), rtol=0, atol=1e-10)


@pytest.mark.parametrize("blades", [None, 5])
def test_one_pixel_image(blades):
    rad = torch.tensor([[[[0.3, 0.0, 1.0]]]], dtype=F64, requires_grad=True)
    S = torch.tensor([[[2.5]]], dtype=F64, requires_grad=True)
    y = scatter_defocus(rad, S, gamma=2, blades=blades)
    # a lone pixel only receives itself: out = C (the zero channel sits at the root floor)
    torch.testing.assert_close(y.detach(), torch.tensor([[[[0.3, ROOT_MIN_RADIANCE, 1.0]]]], dtype=F64))
    y.sum().backward()
    assert torch.isfinite(rad.grad).all() and torch.isfinite(S.grad).all()
    assert abs(float(S.grad)) < 1e-12


# ---------------------------------------------------------------- reach and kernel shape


def test_reach_follows_the_data(monkeypatch):
    assert scatter_reach(torch.zeros(1, 4, 4)) == 1
    assert scatter_reach(torch.tensor([[[0.2, -2.5]]])) == 3
    assert scatter_reach(torch.tensor([[[3.0]]])) == 4
    assert scatter_reach(torch.tensor([[[3.0 - 1e-6]]], dtype=F64)) == 3
    seen = []
    real = scatter_mod._plan_for
    monkeypatch.setattr(scatter_mod, "_plan_for", lambda *a: seen.append(real(*a)[1:]) or real(*a))
    rad = torch.rand(1, 16, 16, 3)
    scatter_defocus(rad, torch.zeros(1, 16, 16), gamma=2)
    scatter_defocus(rad, torch.full((1, 16, 16), 0.5).index_put_((torch.tensor([0]),) * 3, torch.tensor(-2.5)), gamma=2)
    n_offsets = [(2 * ry + 1) * (2 * rx + 1) for ry, rx in seen]
    assert n_offsets == [9, 49]  # all radii 0: one 3x3 pass; max |S| = 2.5: 7x7, not a fixed maximum


@pytest.mark.parametrize("blades,rotation", [(5, 0.0), (6, 0.5), (3, -0.3)])
def test_polygon_kernel_footprint_is_ngon(blades, rotation):
    H = W = 41  # targets within 10 px of the centre see full windows of 10 px: no border effect
    r = 9.4
    rad = torch.zeros(1, H, W, 1, dtype=F64)
    rad[0, 20, 20, 0] = 1.0
    S = torch.full((1, H, W), r, dtype=F64)
    y = scatter_defocus(rad, S, gamma=1, blades=blades, rotation=rotation)[0, :, :, 0]
    # with equal radii every interior target has the same normaliser sum_o w(o), so the output is the
    # kernel itself: y[p] * sum_o w(o) = w(p - source)
    dy, dx = torch.meshgrid(torch.arange(-10, 11, dtype=F64), torch.arange(-10, 11, dtype=F64), indexing="ij")
    k = polygon_aperture_factor(dx, dy, blades, rotation)
    kernel = (0.5 + 0.5 * torch.tanh(4 * (r * k - torch.hypot(dx, dy)))) / (r * r + RADIUS_SQ_OFFSET)
    footprint = y[10:31, 10:31] * kernel.sum()
    torch.testing.assert_close(footprint, kernel, rtol=0, atol=1e-12)
    # its support (weight above half the soft edge) is the regular n-gon of circumradius r
    ang = -rotation + 2 * math.pi * torch.arange(blades, dtype=F64) / blades
    vx, vy = r * torch.cos(ang), r * torch.sin(ang)
    dist = torch.full_like(dx, float("inf"))
    inside = torch.ones_like(dx, dtype=torch.bool)
    for a in range(blades):
        b = (a + 1) % blades
        ex, ey = vx[b] - vx[a], vy[b] - vy[a]
        cross = (ex * (dy - vy[a]) - ey * (dx - vx[a])) / torch.hypot(ex, ey)
        inside &= cross > 0
        dist = torch.minimum(dist, cross.abs())
    clear = dist > 0.3
    half = footprint * (r * r + RADIUS_SQ_OFFSET) > 0.5
    assert torch.equal(half[clear], inside[clear])
    area = blades / 2 * r * r * math.sin(2 * math.pi / blades)
    assert abs(float(inside.sum()) - area) < 0.1 * area  # a real polygon of the right size, not a dot


# ---------------------------------------------------------------- argument errors


def _ok():
    return torch.rand(1, 4, 5, 3), torch.rand(1, 4, 5)


@pytest.mark.parametrize(
    "make,name",
    [
        (lambda: (torch.rand(4, 5, 3), torch.rand(1, 4, 5)), "radiance"),
        (lambda: (torch.rand(1, 4, 5, 3), torch.rand(1, 5, 4)), "defocus"),
        (lambda: (torch.rand(1, 4, 5, 3), torch.rand(4, 5)), "defocus"),
        (lambda: (torch.rand(1, 4, 5, 3).half(), torch.rand(1, 4, 5).half()), "radiance"),
        (lambda: (torch.ones(1, 4, 5, 3, dtype=torch.int64), torch.rand(1, 4, 5)), "radiance"),
        (lambda: (torch.rand(1, 4, 5, 3), torch.rand(1, 4, 5, dtype=F64)), "defocus"),
        (lambda: (torch.rand(1, 4, 5, 3), torch.rand(1, 4, 5, device="meta")), "defocus"),
        (lambda: (torch.rand(1, 4, 5, 3), torch.full((1, 4, 5), float("nan"))), "defocus"),
        (lambda: (torch.rand(1, 4, 5, 3), torch.full((1, 4, 5), float("inf"))), "defocus"),
        (lambda: (torch.full((1, 4, 5, 3), float("inf")), torch.rand(1, 4, 5)), "radiance"),
        (lambda: (-torch.rand(1, 4, 5, 3), torch.rand(1, 4, 5)), "radiance"),
        (lambda: (torch.rand(1, 4, 5, 3), torch.full((1, 4, 5), 1e7)), "defocus"),
        (lambda: (torch.rand(0, 4, 5, 3), torch.rand(0, 4, 5)), "radiance"),
        (lambda: ([[0.5]], torch.rand(1, 4, 5)), "radiance"),
    ],
)
def test_bad_tensors_name_the_argument(make, name):
    rad, S = make()
    with pytest.raises(ValueError, match=name):
        scatter_defocus(rad, S, gamma=2)


@pytest.mark.parametrize(
    "kwargs,name",
    [
        (dict(gamma=0), "gamma"),
        (dict(gamma=-1.0), "gamma"),
        (dict(gamma=float("nan")), "gamma"),
        (dict(gamma="2"), "gamma"),
        (dict(gamma=2, blades=2), "blades"),
        (dict(gamma=2, blades=4.5), "blades"),
        (dict(gamma=2, blades=5, rotation=float("inf")), "rotation"),
    ],
)
@pytest.mark.parametrize("fn", [scatter_defocus, scatter_defocus_reference])
def test_bad_options_name_the_argument(kwargs, name, fn):
    rad, S = _ok()
    with pytest.raises(ValueError, match=name):
        fn(rad, S, **kwargs)


def test_plan_constants_are_built_once_per_reach_and_left_unchanged():
    """_plan_constants: a second call with the same reach, aperture, dtype and device returns the same
    (cached) tensors, and a scatter forward + backward leaves them as they were (they are only read)."""
    scatter_mod._plan_constants.cache_clear()
    first = scatter_mod._plan_constants(3, 3, None, 0.0, torch.float32, torch.device("cpu"))
    copies = [t.clone() for t in first[1:4]]
    rad = torch.rand(2, 9, 9, 3, requires_grad=True)
    S = torch.full((2, 9, 9), 2.4, requires_grad=True)
    scatter_defocus(rad, S, gamma=2).sum().backward()
    again = scatter_mod._plan_constants(3, 3, None, 0.0, torch.float32, torch.device("cpu"))
    assert all(a is b for a, b in zip(first, again))
    assert scatter_mod._plan_constants.cache_info().hits >= 2  # the forward and the backward reused them
    for before, after in zip(copies, again[1:4]):
        assert torch.equal(before, after)
