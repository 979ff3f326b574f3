"""Numerical hard cases through the whole render path.

Every case runs backbone forward (the built-in NeRF, NDC rays of one 8 x 8 patch) -> ScatterHead
(LensParams K_i, focus_i; defocus radius; Algorithm 1) -> MSE loss over the patch (fine and coarse
colours, as the LightningModule does) -> backward, and asserts a finite loss, finite gradients on every
field and lens parameter, and an output that makes sense for the case (stated in each test).

The NeRF is small (depth 2, width 16, 8 coarse + 8 fine samples); its density head is rescaled per case
to make the scene empty, opaque or in between (see :func:`small_nerf`).
"""

from __future__ import annotations

import copy
import math

import pytest
import torch
import torch.nn.functional as F

from dofnerf.api import Rays, SceneInfo
from dofnerf.backbones.nerf.model import NeRFBackbone
from dofnerf.data.rays import grid_pixels, make_rays
from dofnerf.dof.head import ScatterHead
from dofnerf.dof.lens import LensParams
from dofnerf.dof.units import LEGACY_DISPARITY_DIVISOR, LEGACY_MIN_T_NDC
from dofnerf.ops.scatter import MAX_DEFOCUS_RADIUS, ROOT_MIN_RADIANCE, zero_radius_leak

P = 8  # patch side (pixels)
NDC_NEAR = 1.0
SCENE = SceneInfo(ndc=True, near=0.0, far=1.0, ndc_near=NDC_NEAR, scene_bbox=((-1, -1, -1), (1, 1, 1)), num_images=2)
SMALL = dict(depth=2, width=16, skip=-1, xyz_freqs=4, dir_freqs=2, n_coarse=8, n_fine=8)
IMAGE = torch.tensor([0])


def patch_rays(dtype=torch.float32, near: float | None = None, far: float | None = None) -> Rays:
    """NDC rays of a P x P forward-facing camera at the origin (image 0), optionally re-bounded in t."""
    rays = make_rays(
        torch.eye(4, dtype=dtype)[:3], grid_pixels(P, P), torch.zeros(P * P, dtype=torch.int64),
        height=P, width=P, focal_px=1.07 * P, ndc=True, ndc_near=NDC_NEAR, near=0.0, far=1.0,
    )
    if near is not None:
        rays.near = torch.full_like(rays.near, near)
    if far is not None:
        rays.far = torch.full_like(rays.far, far)
    return rays


def small_nerf(*, density_bias: float = 1.0, density_gain: float = 5.0, rgb_bias: float | None = None,
               seed: int = 0, **kw) -> NeRFBackbone:
    """The small NeRF with its density head set to ``gain * W x + bias`` (both networks).

    Defaults (gain 5, bias 1) give a scene with acc from ~0 to ~0.8 and disparity spread over [0, 0.55];
    a bias of -100 empties it (relu density exactly 0), +1e6 makes the first sample opaque.
    ``rgb_bias`` -200 / +200 makes every colour exactly 0 / 1 in float32 (sigmoid saturates).
    """
    torch.manual_seed(seed)
    model = NeRFBackbone(SCENE, **{**SMALL, **kw})
    with torch.no_grad():
        for field in (model.coarse, model.fine):
            field.density.weight.mul_(density_gain)
            field.density.bias.fill_(density_bias)
            if rgb_bias is not None:
                field.rgb.bias.fill_(rgb_bias)
    return model


def _lens(K, focus) -> LensParams:
    return LensParams(2, init_K=K, init_focus_disparity=focus)


def render_path(model, rays, *, lens=None, K=20.0, focus=0.5, target=None, gamma=2.0, units="physical",
                in_focus_radius_px=0.05, mask=None, training=True, lens_values=None):
    """Backbone -> ScatterHead -> MSE -> backward. Returns a dict of everything a test checks.

    ``lens_values=(K, focus)`` (tensors of shape (1,), leaves) bypasses LensParams to reach exact values
    (K = 0, focus = 0) that the softplus parametrisation only approaches. ``mask`` (P, P) multiplies the
    rendered colours before the scatter (exact zeros / isolated highlights).
    """
    lens = lens if lens is not None else (_lens(K, focus) if lens_values is None else None)
    head = ScatterHead(gamma=gamma, units=units, in_focus_radius_px=in_focus_radius_px, ndc_near=rays.ndc_near)
    out = model(rays, training=training)
    colours = {k: v.reshape(1, P, P, 3) for k, v in out.supervised_rgbs().items()}
    if mask is not None:
        colours = {k: v * mask.to(v)[None, :, :, None] for k, v in colours.items()}
    disparity = out.disparity.reshape(1, P, P)
    if lens_values is None:
        index = IMAGE.to(disparity.device)
        K_t, focus_t = lens.K(index), lens.focus_disparity(index)
    else:
        K_t, focus_t = lens_values
    blurred, radius, ran = head(colours, disparity, K_t, focus_t)
    target = torch.full((P * P, 3), 0.5) if target is None else target.reshape(-1, 3)
    target = target.to(disparity)
    loss = sum(F.mse_loss(v.reshape(-1, 3), target) for v in blurred.values())
    model.zero_grad(set_to_none=True)
    params = [p for p in model.parameters()] + ([] if lens is None else list(lens.parameters()))
    leaves = [t for t in (lens_values or ()) if t.requires_grad]
    loss.backward()
    out.rgb, out.disparity, out.acc = out.rgb.detach(), out.disparity.detach(), out.acc.detach()
    out.extras = {k: v.detach() for k, v in out.extras.items()}
    colours = {k: v.detach() for k, v in colours.items()}
    blurred = {k: v.detach() for k, v in blurred.items()}
    return dict(out=out, colours=colours, blurred=blurred, radius=radius.detach(), ran=ran, loss=loss.detach(),
                grads={id(p): p.grad for p in params + leaves}, model=model, lens=lens, leaves=leaves)


def assert_finite(res, *, lens_grad: bool = True):
    """Finite loss, outputs and gradients; every lens parameter that the patch uses gets a gradient."""
    assert torch.isfinite(res["loss"]), res["loss"]
    for name, v in res["blurred"].items():
        assert torch.isfinite(v).all(), name
        assert (v >= 0).all() and (v <= 1 + 1e-5).all(), (name, float(v.min()), float(v.max()))
    for g in res["grads"].values():
        assert g is None or torch.isfinite(g).all()
    for p in res["model"].parameters():
        assert p.grad is None or torch.isfinite(p.grad).all()
    if res["lens"] is not None and lens_grad:
        g = res["lens"].raw_K.grad
        assert g is not None and torch.isfinite(g).all(), "K lost its gradient"
    for leaf in res["leaves"]:
        assert leaf.grad is not None and torch.isfinite(leaf.grad).all()


# ---------------------------------------------------------------------------------------------------
# zero accumulation: empty space, rays of zero length


@pytest.mark.parametrize("gamma", [2.0, 4.0])
@pytest.mark.parametrize("activation", ["relu", "softplus"])
def test_empty_space_zero_accumulation(gamma, activation):
    """Density bias -100: the ray hits nothing. acc = 0, disparity 0 (the far plane, infinitely far),
    colour 0, and the blurred black patch stays black (at most the root floor), K and focus still learn."""
    model = small_nerf(density_bias=-100.0, density_activation=activation)
    res = render_path(model, patch_rays(), gamma=gamma)
    out = res["out"]
    out.acc, out.rgb, out.disparity = out.acc.detach(), out.rgb.detach(), out.disparity.detach()
    assert float(out.acc.max()) < 1e-30 and float(out.rgb.max()) < 1e-30
    assert torch.equal(out.disparity, torch.zeros_like(out.disparity))
    assert res["ran"]  # |S| = K * focus = 10 px > the patch
    torch.testing.assert_close(res["radius"], torch.full((1, P, P), -10.0))
    assert float(res["blurred"]["rgb"].max()) <= ROOT_MIN_RADIANCE * (1 + 1e-4)
    assert_finite(res)


@pytest.mark.parametrize("t", [0.0, 0.5, 1.0])
def test_rays_with_near_equal_far(t):
    """near == far: zero-length intervals, alpha 0, acc 0; the expected termination is the bound itself,
    so the disparity is (1 - t) / ndc_near; the fine PDF (all-zero weights) stays finite."""
    model = small_nerf(density_bias=50.0)
    res = render_path(model, patch_rays(near=t, far=t), K=20.0, focus=0.25)
    out = res["out"]
    assert torch.equal(out.acc, torch.zeros_like(out.acc)) and torch.equal(out.rgb, torch.zeros_like(out.rgb))
    torch.testing.assert_close(out.disparity, torch.full_like(out.disparity, (1 - t) / NDC_NEAR))
    assert torch.isfinite(out.extras["t_samples"]).all() and torch.equal(out.extras["t_samples"], torch.full_like(out.extras["t_samples"], t))
    assert_finite(res)


# ---------------------------------------------------------------------------------------------------
# all-black patches: the 1/gamma root at 0


@pytest.mark.parametrize("gamma", [0.5, 1.0, 2.0, 4.0])
def test_all_black_patch(gamma):
    """Opaque-ish scene with colour exactly 0 (rgb bias -200): x^(1/gamma) at x = 0 has an infinite slope;
    the guard ROOT_MIN_RADIANCE keeps output <= 1e-5 and the gradients finite. gamma = 1: exactly 0."""
    model = small_nerf(rgb_bias=-200.0)
    with torch.no_grad():
        assert float(model(patch_rays()).rgb.max()) == 0.0
    black = torch.zeros(P, P, 3)
    res = render_path(model, patch_rays(), gamma=gamma, target=black)
    assert res["ran"]
    top = float(res["blurred"]["rgb"].max())
    assert top == 0.0 if gamma == 1.0 else top <= ROOT_MIN_RADIANCE * (1 + 1e-4)
    assert float(res["loss"]) <= 2 * ROOT_MIN_RADIANCE**2 * (1 + 1e-3)
    assert_finite(res)


@pytest.mark.parametrize("gamma", [2.0, 4.0])
def test_half_black_patch_gradient_reaches_the_field(gamma):
    """Left half exactly black next to lit pixels: the black targets take light from their neighbours
    (so their values leave the floor) and the field still gets a non-zero, finite gradient."""
    mask = torch.ones(P, P)
    mask[:, : P // 2] = 0.0
    res = render_path(small_nerf(), patch_rays(), gamma=gamma, mask=mask, K=20.0, focus=0.0)
    assert_finite(res)
    blurred = res["blurred"]["rgb"][0]
    assert float(blurred[:, P // 2 - 1].min()) > 10 * ROOT_MIN_RADIANCE  # light spilled into the black half
    grads = [p.grad for p in res["model"].parameters() if p.grad is not None]
    assert grads and max(float(g.abs().max()) for g in grads) > 0


# ---------------------------------------------------------------------------------------------------
# apertures: radius beyond the patch, K = 0, runaway K


@pytest.mark.parametrize("K", [1e3, 1e5])
def test_radius_larger_than_the_patch(K):
    """Every radius >> the patch diagonal: every target receives every source with the same weight
    1/(r_q^2 + 0.2), so the blurred patch is constant (the weighted power mean of the patch, between
    its min and max). The op clips its offsets to the patch (cost of the patch, not of the radius)."""
    res = render_path(small_nerf(), patch_rays(), K=K, focus=5.0)  # focus beyond the near plane: |S| >= 4.4 K
    assert float(res["radius"].abs().min()) > 4 * K
    assert_finite(res)
    sharp, blurred = res["colours"]["rgb"][0].detach(), res["blurred"]["rgb"][0].detach()
    spread = blurred.reshape(-1, 3).std(0)
    assert float(spread.max()) < 1e-4 * float(sharp.reshape(-1, 3).std(0).max()) + 1e-6
    lo, hi = sharp.reshape(-1, 3).min(0).values, sharp.reshape(-1, 3).max(0).values
    assert ((blurred.reshape(-1, 3) >= lo - 1e-6) & (blurred.reshape(-1, 3) <= hi + 1e-6)).all()


def test_runaway_aperture_raises_instead_of_nan():
    """|S| > MAX_DEFOCUS_RADIUS (1e6 px) would underflow every weight in float32 (0 / 0): it raises,
    naming the guard, rather than training on NaN."""
    K = torch.tensor([1e7], requires_grad=True)
    with pytest.raises(ValueError, match="MAX_DEFOCUS_RADIUS"):
        render_path(small_nerf(), patch_rays(), lens_values=(K, torch.tensor([5.0])))


def test_K_zero_through_lens_params_is_in_focus_with_a_live_gradient():
    """init_K = 0 (softplus: K = SOFTPLUS_INVERSE_MIN): |S| < in_focus_radius_px, so the colours pass
    through unblurred (no 0.28% leak), but K and the focus still get a finite, non-zero gradient
    (an aperture that reached the in-focus zone can grow again)."""
    model = small_nerf()
    res = render_path(model, patch_rays(), K=0.0, focus=0.3)
    assert not res["ran"]
    for name, v in res["blurred"].items():
        assert torch.equal(v, res["colours"][name])
    assert_finite(res)
    assert float(res["lens"].raw_K.grad[0]) != 0.0


@pytest.mark.parametrize("gamma", [2.0, 4.0])
def test_K_exactly_zero_scattered(gamma):
    """K = 0 exactly with the skip off: all radii 0, a 3x3 gather whose neighbours carry
    zero_radius_leak() (~0.28%) of the weight. |out^g - c^g| <= leak, so |out - c| <= leak^(1/g);
    the gradient of |S| at S = 0 is 0 (sign(0)), so K's gradient is 0, not NaN."""
    K = torch.zeros(1, requires_grad=True)
    focus = torch.full((1,), 0.3, requires_grad=True)
    res = render_path(small_nerf(), patch_rays(), lens_values=(K, focus), gamma=gamma, in_focus_radius_px=0.0)
    assert res["ran"]
    assert_finite(res)
    sharp, blurred = res["colours"]["rgb"].detach(), res["blurred"]["rgb"].detach()
    assert float((blurred - sharp).abs().max()) <= zero_radius_leak() ** (1 / gamma)
    assert float((blurred**gamma - sharp**gamma).abs().max()) <= zero_radius_leak() + 1e-6
    assert float(K.grad) == 0.0 and float(focus.grad) == 0.0


# ---------------------------------------------------------------------------------------------------
# focus at, before and beyond the scene bounds


@pytest.mark.parametrize("units", ["physical", "legacy"])
@pytest.mark.parametrize("focus", [0.0, 1e-6, 0.5, 1.0 / NDC_NEAR, 1.5, 50.0])
def test_focus_at_and_beyond_the_bounds(focus, units):
    """Focus disparity 0 (infinity, the far bound), 0+, inside, at the near plane (1/ndc_near) and
    beyond it. Physical units: disparity is in [0, 1/ndc_near], so S >= 0 everywhere for focus 0 and
    S <= 0 everywhere for a focus at or beyond the near plane."""
    K = torch.full((1,), 6.0, requires_grad=True)
    f = torch.full((1,), focus, requires_grad=True)
    res = render_path(small_nerf(), patch_rays(), lens_values=(K, f), units=units)
    assert_finite(res)
    radius = res["radius"]
    if units == "physical":
        if focus == 0.0:
            assert (radius >= 0).all()
        if focus >= 1.0 / NDC_NEAR:
            assert (radius <= 0).all()
    else:  # legacy disparity (1 / t) / 5 is at least 1/5 (t <= 1) and at most 1 / (5 LEGACY_MIN_T_NDC)
        d = radius / 6.0 + focus
        assert float(d.min()) >= 1 / LEGACY_DISPARITY_DIVISOR - 1e-4
        assert float(d.max()) <= 1 / (LEGACY_MIN_T_NDC * LEGACY_DISPARITY_DIVISOR) + 1e-3


# ---------------------------------------------------------------------------------------------------
# lens parameters pushed towards 0 by the optimiser


def test_optimiser_pushes_lens_to_zero_then_recovers():
    """300 Adam steps (lr 0.3) on MSE(blurred, sharp) + 1e-3 (K + focus) drive K and the focus towards 0
    (K into the in-focus zone, where the head stops blurring): both stay positive and finite, gradients
    stay finite. Then a target blurred by (K = 20, focus = 0.3) pulls the lens back out: within 300
    steps of a fresh Adam the loss falls 5x and K grows 100x. The field is fixed (rendered once, no
    jitter), so only the lens moves."""
    model = small_nerf()
    rays = patch_rays()
    with torch.no_grad():
        out = model(rays, training=False)
    sharp = out.rgb.reshape(1, P, P, 3)
    disparity = out.disparity.reshape(1, P, P)
    lens = _lens(20.0, 0.5)
    head = ScatterHead(gamma=2.0, in_focus_radius_px=0.05)

    def run(target, steps, prior):
        opt = torch.optim.Adam(lens.parameters(), lr=0.3)
        losses, skipped = [], 0
        for _ in range(steps):
            K, focus = lens.K(IMAGE), lens.focus_disparity(IMAGE)
            blurred, _, ran = head({"rgb": sharp}, disparity, K, focus)
            loss = F.mse_loss(blurred["rgb"], target) + prior * (K + focus).sum()
            opt.zero_grad()
            loss.backward()
            assert torch.isfinite(loss) and torch.isfinite(lens.raw_K.grad).all() and torch.isfinite(lens.raw_focus.grad).all()
            assert lens.raw_K.grad[0] != 0  # never a dead parameter, in focus or not
            opt.step()
            skipped += int(not ran)
            losses.append(float(loss.detach()))
            K_all = lens.K().detach()
            assert torch.isfinite(K_all).all() and (K_all > 0).all() and (lens.focus_disparity() > 0).all()
        return losses, skipped

    _, skipped = run(sharp, 300, prior=1e-3)
    K_pushed, focus_pushed = float(lens.K(IMAGE).detach()), float(lens.focus_disparity(IMAGE).detach())
    assert 0 < K_pushed < 0.05 and 0 < focus_pushed < 0.5 and skipped > 100
    with torch.no_grad():
        target = head({"rgb": sharp}, disparity, torch.tensor([20.0]), torch.tensor([0.3]))[0]["rgb"]
    losses, _ = run(target, 300, prior=0.0)
    assert losses[-1] < 0.2 * losses[0]  # measured 7.7x: (K, focus) = (10.7, 0+) also explains the blur
    assert float(lens.K(IMAGE).detach()) > 100 * K_pushed


# ---------------------------------------------------------------------------------------------------
# disparity near 0 (far) and near the NDC near plane (t ~ 0)


@pytest.mark.parametrize("units", ["physical", "legacy"])
@pytest.mark.parametrize("where", ["far", "near_plane"])
def test_disparity_at_the_extremes(where, units):
    """An opaque surface (density 1e6: alpha = 1, the ALPHA_MAX_GAP guard) just before the far plane
    (t in [0.9999, 1]: disparity ~ 1e-4) or at the near plane (t in [0, 1e-4]: disparity ~ 1/ndc_near;
    in legacy units (1/t)/5 is capped by LEGACY_MIN_T_NDC). Everything stays finite; the disparity is
    where the surface is."""
    near, far = (0.9999, 1.0) if where == "far" else (0.0, 1e-4)
    model = small_nerf(density_bias=1e6, density_gain=0.0)
    res = render_path(model, patch_rays(near=near, far=far), K=2.0, focus=0.5, units=units)
    out = res["out"]
    assert float(out.acc.min()) > 0.999
    expected = (1 - near) / NDC_NEAR
    torch.testing.assert_close(out.disparity, torch.full_like(out.disparity, expected), atol=2e-4, rtol=0)
    assert_finite(res)


# ---------------------------------------------------------------------------------------------------
# very bright highlights


def test_single_bright_highlight_on_black():
    """One pixel at exactly 1 (rgb bias +200, density bias 20: acc = 1 in float32), all others exactly 0,
    blurred by radii of about 3 px (surface at disparity ~0.98, K = 3, focus at infinity): the highlight spreads into a disc (its neighbours leave the floor), nothing exceeds 1,
    and gamma = 4 keeps the bokeh brighter than gamma = 2 (power means grow with the exponent, and the
    weights do not depend on gamma)."""
    mask = torch.zeros(P, P)
    mask[P // 2, P // 2] = 1.0
    model = small_nerf(density_bias=20.0, rgb_bias=200.0)
    results = {}
    for gamma in (2.0, 4.0):
        res = render_path(model, patch_rays(), K=3.0, focus=0.0, gamma=gamma, mask=mask,
                          target=mask[:, :, None].expand(P, P, 3))
        assert 1.0 - 1e-6 <= float(res["colours"]["rgb"].max()) <= 1.0
        assert_finite(res)
        blurred = res["blurred"]["rgb"][0].detach()
        assert float(blurred[P // 2, P // 2 + 1].min()) > 0.01  # the neighbour took light
        assert float(blurred[P // 2, P // 2].max()) < 1.0  # and the highlight gave some away
        results[gamma] = blurred
    assert (results[4.0] >= results[2.0] - 1e-6).all()


# ---------------------------------------------------------------------------------------------------
# float32 against float64

#: Tolerances of float32 against float64 on the same inputs (same weights, rays, lens; no jitter).
#: Each float32 rounding is at most eps/2 = 6e-8 relative; the path composes a few tens of roundings
#: per output (positional encoding, two 16-wide layers, a 16-sample log-space cumsum, a scatter sum over
#: up to (2R + 1)^2 = 121 offsets for R = 5, one division, one root), most of them averaging rather than
#: amplifying errors, so outputs in [0, 1] should agree to ~1e-7..1e-6 and gradients (one more pass of
#: the same sums, then reductions over the patch) to ~1e-6 of their largest entry. Measured here:
#: 9e-8 (outputs) and 8e-7 relative (gradients). The bounds are ~10x that: a real precision bug
#: (a lost guard, a float32 cancellation such as 1 + tanh(z) for z << 0) shows up as 1e-4 or worse.
F32_OUTPUT_ATOL = 1e-6
F32_GRAD_RTOL = 1e-5


@pytest.mark.parametrize("gamma", [2.0, 4.0])
def test_float32_matches_float64(gamma):
    model32 = small_nerf()
    model64 = copy.deepcopy(model32).double()
    lens32 = _lens(12.0, 0.2)
    lens64 = copy.deepcopy(lens32).double()
    r32 = render_path(model32, patch_rays(torch.float32), lens=lens32, gamma=gamma, training=False)
    r64 = render_path(model64, patch_rays(torch.float64), lens=lens64, gamma=gamma, training=False)
    assert_finite(r32)
    assert r32["blurred"]["rgb"].dtype == torch.float32 and r64["blurred"]["rgb"].dtype == torch.float64
    for name in r32["blurred"]:
        diff = (r32["blurred"][name].double() - r64["blurred"][name]).abs().max()
        assert float(diff) < F32_OUTPUT_ATOL, (name, float(diff))
    assert abs(float(r32["loss"]) - float(r64["loss"])) < F32_OUTPUT_ATOL
    pairs = list(zip(list(model32.parameters()) + list(lens32.parameters()),
                     list(model64.parameters()) + list(lens64.parameters())))
    for p32, p64 in pairs:
        if p64.grad is None:
            assert p32.grad is None
            continue
        scale = float(p64.grad.abs().max())
        err = float((p32.grad.double() - p64.grad).abs().max())
        assert err <= F32_GRAD_RTOL * scale + 1e-9, (err, scale)


# ---------------------------------------------------------------------------------------------------
# mixed precision

#: bf16 keeps 8 mantissa bits (relative 3.9e-3 per rounding); the MLP runs in it, sampling, volume
#: rendering and the scatter in float32. Colour differences up to a few 1e-2 are bf16 rounding of the
#: sigmoid inputs, not a failure (the backbone's own test uses the same bound).
BF16_OUTPUT_ATOL = 0.03
#: float16 has 11 mantissa bits (4.9e-4); the same path under fp16 autocast agrees with float32 to ~1e-3.
FP16_OUTPUT_ATOL = 0.01


def _mixed_precision_case(device: str, dtype: torch.dtype, atol: float):
    model = small_nerf().to(device)
    lens = _lens(12.0, 0.2).to(device)
    rays = patch_rays().to(device)
    ref = render_path(model, rays, lens=lens, training=False)
    ref_out = {k: v.detach().clone() for k, v in ref["blurred"].items()}
    with torch.autocast(device_type=device, dtype=dtype):
        res = render_path(model, rays, lens=lens, training=False)
    assert_finite(res)
    for name, v in res["blurred"].items():
        assert v.dtype == torch.float32
        assert float((v - ref_out[name]).abs().max()) < atol, name


def test_bf16_autocast_on_cpu():
    _mixed_precision_case("cpu", torch.bfloat16, BF16_OUTPUT_ATOL)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
@pytest.mark.parametrize("dtype,atol", [(torch.float16, FP16_OUTPUT_ATOL), (torch.bfloat16, BF16_OUTPUT_ATOL)])
def test_autocast_on_cuda(dtype, atol):
    _mixed_precision_case("cuda", dtype, atol)
