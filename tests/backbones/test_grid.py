"""Tests of the fast grid backbone (dofnerf.backbones.grid)."""

from __future__ import annotations

import inspect
import math
import time

import pytest
import torch
from omegaconf import OmegaConf
from torch import Tensor

from dofnerf.api import Rays, RenderOutput, SceneInfo
from dofnerf.config import compose
from dofnerf.config.schema import TrainConfig
from dofnerf.data.rays import image_rays
from dofnerf.backbones.grid.field import (
    TriPlaneField,
    is_dyadic_resolution,
    plane_total_variation,
    plane_total_variation_reference,
    triplane_features,
    triplane_features_reference,
    upsample_plane,
)
from dofnerf.backbones.grid.model import DEFAULT_LRS, GridBackbone, padded_weights
from dofnerf.backbones.grid.occupancy import OccupancyGrid, cell_indices, cell_indices_reference
from dofnerf.backbones.grid.proposal import (
    INTERLEVEL_EPS,
    interlevel_loss,
    outer_measure,
    outer_measure_bounds,
    outer_measure_reference,
)
from dofnerf.errors import ConfigError
from dofnerf.runs.scores import psnr
from dofnerf.runs.run import train_run
from dofnerf.testing import check_backbone
from dofnerf.testing.scene import load_plane_scene
from dofnerf.train.optim import build_optimizer

from tests.backbones import TINY, scene_info
from tests.integration.conftest import smoke_overrides

BBOX = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])


def tiny(**overrides) -> GridBackbone:
    torch.manual_seed(0)
    return GridBackbone(scene_info=scene_info(), **{**TINY, **overrides})


def random_rays(n: int, dtype=torch.float32, seed: int = 1) -> Rays:
    g = torch.Generator().manual_seed(seed)
    origins = torch.empty(n, 3).uniform_(-0.5, 0.5, generator=g)
    origins[:, 2] = -1.0
    directions = torch.empty(n, 3).uniform_(-0.3, 0.3, generator=g)
    directions[:, 2] = 2.0
    viewdirs = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    return Rays(origins.to(dtype), directions.to(dtype), viewdirs.to(dtype), torch.zeros(n, dtype=dtype),
                torch.ones(n, dtype=dtype), torch.zeros(n, dtype=torch.int64), ndc=True, ndc_near=1.0)


def total_loss(model: GridBackbone, out: RenderOutput) -> torch.Tensor:
    loss = (out.rgb - 0.5).square().mean() + out.disparity.mean() * 0.01
    return loss + sum(model.extra_losses(out, {}, step=0).values())


# -- pure pieces against their references ----------------------------------------------------------


def test_triplane_features_match_reference_and_gradcheck():
    g = torch.Generator().manual_seed(0)
    planes = torch.randn(3, 3, 7, 7, generator=g, dtype=torch.float64)
    coords = torch.rand(50, 3, generator=g, dtype=torch.float64) * 2.4 - 1.2  # some outside the box
    assert torch.allclose(triplane_features(planes, coords), triplane_features_reference(planes, coords),
                          atol=1e-12)
    p = planes[:, :1, :4, :4].clone().requires_grad_(True)
    c = torch.rand(5, 3, generator=g, dtype=torch.float64) * 1.8 - 0.9
    assert torch.autograd.gradcheck(lambda q: triplane_features(q, c), (p,))


def test_triplane_lookup_gradient_matches_autograd_reference():
    """The hand-written backward of the fused lookup (_TriPlaneLookup) against autograd through the
    float64 corner-loop reference, several channels, points inside and outside the box, and a strided
    plane view (the coarse-to-fine levels read one)."""
    g = torch.Generator().manual_seed(1)
    full = torch.randn(3, 4, 9, 9, generator=g, dtype=torch.float64, requires_grad=True)
    coords = torch.rand(40, 3, generator=g, dtype=torch.float64) * 2.4 - 1.2
    weights = torch.randn(40, 4, generator=g, dtype=torch.float64)
    for view in (lambda p: p, lambda p: p[:, :, ::2, ::2]):
        fast = triplane_features(view(full).contiguous(), coords)
        (grad_fast,) = torch.autograd.grad((fast * weights).sum(), full)
        ref = triplane_features_reference(view(full), coords)
        (grad_ref,) = torch.autograd.grad((ref * weights).sum(), full)
        assert torch.allclose(fast, ref, atol=1e-12)
        assert torch.allclose(grad_fast, grad_ref, atol=1e-10)
    with torch.no_grad():  # the no-grad path gives the same values
        assert torch.allclose(triplane_features(full, coords), triplane_features_reference(full, coords), atol=1e-12)


def test_triplane_shape_errors():
    with pytest.raises(ValueError, match="planes"):
        triplane_features(torch.zeros(2, 1, 4, 4), torch.zeros(3, 3))
    with pytest.raises(ValueError, match="coords"):
        triplane_features(torch.zeros(3, 1, 4, 4), torch.zeros(3, 2))


def test_dyadic_resolutions():
    assert is_dyadic_resolution(129, 17) and is_dyadic_resolution(17, 17)
    assert not is_dyadic_resolution(128, 17) and not is_dyadic_resolution(9, 17)
    with pytest.raises(ValueError, match="resolution 20"):
        TriPlaneField([20], 5, 2, BBOX)


def test_upsample_plane_preserves_bilinear_function():
    g = torch.Generator().manual_seed(0)
    planes = torch.randn(3, 2, 5, 5, generator=g, dtype=torch.float64)
    coords = torch.rand(200, 3, generator=g, dtype=torch.float64) * 2 - 1
    up = upsample_plane(planes, 17)
    assert up.shape == (3, 2, 17, 17)
    assert torch.allclose(triplane_features(planes, coords), triplane_features(up, coords), atol=1e-12)


def test_field_level_upsample_preserves_function_and_parameters():
    field = TriPlaneField([17, 33], 5, 3, BBOX).double()
    params = [p for p in field.parameters()]
    shapes = [p.shape for p in params]
    x = torch.rand(500, 3, dtype=torch.float64) * 2 - 1
    before = field(x)
    assert field.current_resolution(0) == 5 and field.current_resolution(1) == 5
    for level in (1, 2, 3):
        assert field.set_level(level)
        assert torch.allclose(field(x), before, atol=1e-12)
    assert field.current_resolution(0) == 17 and field.current_resolution(1) == 33
    assert [p.shape for p in field.parameters()] == shapes
    assert all(a is b for a, b in zip(params, field.parameters()))
    assert not field.set_level(3)
    with pytest.raises(ValueError, match="only grow"):
        field.set_level(1)


def test_outer_measure_matches_reference():
    g = torch.Generator().manual_seed(0)
    tq = torch.sort(torch.rand(6, 9, generator=g, dtype=torch.float64), dim=-1).values
    ts = torch.sort(torch.rand(6, 12, generator=g, dtype=torch.float64), dim=-1).values
    ts[:, 0], ts[:, -1] = 0.0, 1.0
    ws = torch.rand(6, 11, generator=g, dtype=torch.float64)
    assert torch.allclose(outer_measure(tq, ts, ws), outer_measure_reference(tq, ts, ws), atol=1e-12)
    # shared edges: an interval touching another at one point does not overlap it
    t = torch.tensor([[0.0, 0.25, 0.5, 0.75, 1.0]], dtype=torch.float64)
    w = torch.tensor([[0.1, 0.2, 0.3, 0.4]], dtype=torch.float64)
    assert torch.allclose(outer_measure(t, t, w), w)
    # precomputed bounds (the renderer's search, reused by the interlevel loss) give the same measure
    bounds = outer_measure_bounds(tq, ts)
    assert torch.equal(outer_measure(tq, ts, ws, bounds), outer_measure(tq, ts, ws))
    w_main = torch.rand(6, 8, generator=g, dtype=torch.float64)
    assert torch.equal(interlevel_loss(tq, w_main, ts, ws, bounds), interlevel_loss(tq, w_main, ts, ws))


def test_grid_interlevel_loss_uses_the_forward_bounds():
    model = tiny()
    out = model(random_rays(12), training=True)
    ex = out.extras
    fresh = interlevel_loss(ex["t_edges"], ex["weights"], ex["proposal_edges"], ex["proposal_weights"])
    assert torch.equal(model.extra_losses(out, {}, step=0)["interlevel"], model.interlevel_weight * fresh)


def test_interlevel_loss_cases():
    t = torch.linspace(0, 1, 9, dtype=torch.float64).expand(3, 9).contiguous()
    w = torch.rand(3, 8, dtype=torch.float64) * 0.1
    assert float(interlevel_loss(t, w, t, w)) == pytest.approx(0.0, abs=1e-15)
    w_prop = (0.5 * w).requires_grad_(True)
    loss = interlevel_loss(t, w, t, w_prop)
    assert float(loss.detach()) > 0
    loss.backward()
    assert torch.isfinite(w_prop.grad).all() and (w_prop.grad <= 0).all()
    # INTERLEVEL_EPS: main weights exactly zero give a finite zero loss
    zero = interlevel_loss(t, torch.zeros(3, 8, dtype=torch.float64), t, torch.zeros(3, 8, dtype=torch.float64))
    assert torch.isfinite(zero) and float(zero) == 0.0 and INTERLEVEL_EPS > 0


def test_plane_total_variation_matches_autograd_reference():
    g = torch.Generator().manual_seed(3)
    full = torch.randn(3, 2, 9, 9, generator=g, dtype=torch.float64, requires_grad=True)
    for planes in (full, full[:, :, ::2, ::2]):  # the coarse-to-fine level reads a strided view
        fast = plane_total_variation(planes)
        ref = plane_total_variation_reference(planes)
        assert torch.allclose(fast, ref, rtol=1e-12, atol=0)
        (g_fast,) = torch.autograd.grad(fast * 3.0, full)
        (g_ref,) = torch.autograd.grad(ref * 3.0, full)
        assert torch.allclose(g_fast, g_ref, rtol=1e-10, atol=1e-14)
    assert torch.autograd.gradcheck(plane_total_variation, (torch.randn(2, 4, 5, dtype=torch.float64, requires_grad=True),))
    # several planes of different shapes in one call: the sum of the per-plane values and gradients
    other = torch.randn(3, 1, 5, 7, generator=g, dtype=torch.float64, requires_grad=True)
    fast = plane_total_variation(full, full[:, :, ::4, ::4], other)
    ref = (plane_total_variation_reference(full) + plane_total_variation_reference(full[:, :, ::4, ::4])
           + plane_total_variation_reference(other))
    assert torch.allclose(fast, ref, rtol=1e-12, atol=0)
    grads_fast = torch.autograd.grad(fast, [full, other])
    grads_ref = torch.autograd.grad(ref, [full, other])
    for a, b in zip(grads_fast, grads_ref):
        assert torch.allclose(a, b, rtol=1e-10, atol=1e-14)
    assert torch.autograd.gradcheck(
        plane_total_variation,
        (torch.randn(2, 4, 5, dtype=torch.float64, requires_grad=True),
         torch.randn(1, 3, 3, dtype=torch.float64, requires_grad=True)),
    )
    with pytest.raises(ValueError, match="at least one plane"):
        plane_total_variation()


def test_cell_indices_match_reference():
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(40, 3, generator=g) * 2.6 - 1.3  # outside points clamp to border cells
    assert torch.equal(cell_indices(pts, BBOX, 6), cell_indices_reference(pts, BBOX, 6))


def test_occupancy_update_marks_dense_half():
    grid = OccupancyGrid(BBOX, resolution=8, ema_decay=0.9, alpha_threshold=0.01)
    assert grid.occupied.all()  # before the first update everything counts as occupied
    grid.update(lambda p: torch.where(p[:, 0] > 0, 100.0, 0.0))
    centres = grid.cell_centres()
    assert torch.equal(grid.occupied, centres[:, 0] > 0)
    assert grid.query(torch.tensor([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]])).tolist() == [True, False]
    # the EMA keeps a cell occupied for a while after its density drops
    grid.update(lambda p: torch.zeros(p.shape[0]))
    assert torch.equal(grid.occupied, centres[:, 0] > 0)


def test_cell_centres_invert_cell_indices():
    grid = OccupancyGrid(BBOX, resolution=5)
    assert torch.equal(cell_indices(grid.cell_centres(), BBOX, 5), torch.arange(125))
    some = torch.tensor([0, 7, 31, 124])
    assert torch.equal(grid.cell_centres(some), grid.cell_centres()[some])


def test_occupancy_update_in_parts_refreshes_each_cell_once_per_cycle():
    parts = 4
    grid = OccupancyGrid(BBOX, resolution=6, ema_decay=0.9, alpha_threshold=0.01, num_parts=parts)
    full = OccupancyGrid(BBOX, resolution=6, ema_decay=0.9, alpha_threshold=0.01)
    seen: list[Tensor] = []

    def density(p: Tensor) -> Tensor:
        seen.append(cell_indices(p, BBOX, 6))
        return torch.where(p[:, 0] > 0, 100.0, 0.0)

    grid.update(density)  # the first update evaluates every cell
    assert torch.equal(seen[-1], torch.arange(216))
    full.update(density)
    assert torch.equal(grid.occupied, full.occupied)
    refreshed = []
    for _ in range(parts):
        grid.update(density)
        refreshed.append(seen[-1])
    assert [int(r.numel()) for r in refreshed] == [216 // parts] * parts
    assert torch.equal(torch.sort(torch.cat(refreshed)).values, torch.arange(216))
    # every cell decays at every update; the refreshed ones then take the max with the new value, so a
    # dense cell of subset k was last reset to 100 at update k of the cycle and has decayed since
    for _ in range(parts):
        full.update(density)
    since_refresh = parts - 1 - torch.arange(216) % parts
    expected = torch.where(full.density_ema > 0, 100.0 * 0.9 ** since_refresh.double(), 0.0).float()
    assert torch.allclose(grid.density_ema, expected)
    assert torch.equal(grid.occupied, full.occupied)


def test_occupancy_mean_threshold_keeps_young_field():
    grid = OccupancyGrid(BBOX, resolution=8, alpha_threshold=0.01)
    # every density below the absolute threshold: the mean threshold keeps the denser cells
    grid.update(lambda p: 1e-3 * (1.0 + p[:, 2]))
    assert 0.3 < grid.occupied_fraction() < 0.7


# -- the backbone --------------------------------------------------------------------------------


def test_level_sample_fractions_follow_the_coarse_to_fine_level():
    model = tiny(level_sample_fractions=[0.5, 0.75])
    rays = random_rays(20)
    expected = {0: (8, 4), 5: (12, 6), 10: (16, 8)}  # before, between and after upsample_steps [5, 10]
    for step, (coarse, main) in expected.items():
        model.on_train_step(step)
        assert model.sample_counts() == (coarse, main)
        for training in (True, False):
            out = model(rays, training=training)
            assert out.extras["proposal_weights"].shape == (20, coarse)
            assert out.extras["weights"].shape == (20, main)
            assert out.stats["sampler_evals_per_ray"] <= coarse and out.stats["fine_evals_per_ray"] <= main
    assert tiny(level_sample_fractions=[0.01]).sample_counts() == (1, 1)  # at least one interval
    with pytest.raises(ConfigError, match="level_sample_fractions"):
        tiny(level_sample_fractions=[0.5, 0.5, 0.5])  # more entries than levels before the last
    with pytest.raises(ConfigError, match="level_sample_fractions"):
        tiny(level_sample_fractions=[1.5])


def test_shapes_dtypes_and_stats():
    model = tiny()
    rays = random_rays(33)
    for training in (True, False):
        out = model(rays, training=training)
        assert out.rgb.shape == (33, 3) and out.rgb.dtype == torch.float32
        assert out.disparity.shape == (33,) and out.acc.shape == (33,)
        assert ((out.rgb >= 0) & (out.rgb <= 1)).all()
        assert ((out.acc >= 0) & (out.acc <= 1 + 1e-6)).all()
        assert not [k for k in out.extras if k.endswith("_rgb")]
        assert out.extras["weights"].shape == (33, 8)
        assert out.extras["proposal_weights"].shape == (33, 16)
        assert isinstance(out.stats["field_evals_per_ray"], float)
        assert 0 < out.stats["fine_evals_per_ray"] <= 8 and 0 < out.stats["sampler_evals_per_ray"] <= 16
        assert out.stats["field_evals_per_ray"] == pytest.approx(
            out.stats["fine_evals_per_ray"] + out.stats["sampler_evals_per_ray"]
        )
        assert out.stats["color_evals_per_ray"] <= out.stats["fine_evals_per_ray"]
    chunked = model.render_rays_chunked(rays, chunk=10)
    assert torch.allclose(chunked.rgb, model(rays, training=False).rgb, atol=1e-6)


def test_gradients_finite_and_reach_every_group():
    model = tiny(upsample_steps=[])
    out = model(random_rays(64), training=True)
    losses = model.extra_losses(out, {}, step=0)
    assert set(losses) == {"interlevel", "tv", "distortion"}
    total_loss(model, out).backward()
    for name, params in model.param_groups().items():
        grads = [p.grad for p in params if p.grad is not None]
        assert grads, name
        assert all(torch.isfinite(g).all() for g in grads)
        assert any(g.abs().sum() > 0 for g in grads), name


def test_distortion_loss_reads_edges_normalised_per_ray():
    """The loss sees t mapped to [0, 1] per ray (scene units drop out), weight 0 turns it off, and a
    degenerate ray with near == far stays finite (MIN_RAY_SPAN)."""
    from dofnerf.backbones.grid.model import MIN_RAY_SPAN
    from dofnerf.ops.volume import distortion_loss

    model = tiny(upsample_steps=[])
    rays = random_rays(32)
    out = model(rays, training=True)
    s = out.extras["s_edges"]
    span = (rays.far - rays.near)[:, None]
    assert torch.allclose(s, (out.extras["t_edges"] - rays.near[:, None]) / span)
    assert float(s.min()) >= -1e-6 and float(s.max()) <= 1.0 + 1e-6
    expected = model.distortion_weight * distortion_loss(out.extras["weights"], s).mean()
    assert torch.allclose(model.extra_losses(out, {}, step=0)["distortion"], expected)
    assert "distortion" not in tiny(distortion_weight=0.0).extra_losses(out, {}, step=0)
    assert MIN_RAY_SPAN > 0
    degenerate = Rays(rays.origins, rays.directions, rays.viewdirs, rays.near, rays.near.clone(), rays.image_index,
                      ndc=True, ndc_near=1.0)
    out = model(degenerate, training=True)
    assert torch.isfinite(out.extras["s_edges"]).all()
    assert torch.isfinite(model.extra_losses(out, {}, step=0)["distortion"])


def test_empty_space_is_finite():
    model = tiny()
    with torch.no_grad():
        model.decoder.density_net[2].bias[0] = -40.0  # density ~ 4e-18 everywhere
        model.proposal.head[2].bias[0] = -40.0
    rays = random_rays(16)
    out = model(rays, training=True)
    assert torch.allclose(out.acc, torch.zeros(16), atol=1e-6)
    assert torch.allclose(out.disparity, torch.zeros(16), atol=1e-6)  # t_far = 1: infinitely far
    total_loss(model, out).backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    # every cell empty: the field is never evaluated, acc is exactly 0, gradients still finite
    model.zero_grad()
    model.occupancy.occupied.zero_()
    out = model(rays, training=True)
    assert out.stats["field_evals_per_ray"] == 0.0 and out.stats["sampler_evals_per_ray"] == 0.0
    assert torch.equal(out.acc, torch.zeros(16)) and torch.isfinite(out.disparity).all()
    total_loss(model, out).backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


def test_eval_is_deterministic_training_is_not():
    model = tiny()
    rays = random_rays(20)
    a, b = model(rays, training=False), model(rays, training=False)
    assert torch.equal(a.rgb, b.rgb) and torch.equal(a.disparity, b.disparity)
    c, d = model(rays, training=True), model(rays, training=True)
    assert not torch.equal(c.rgb, d.rgb)


def test_float64():
    model = tiny().double()
    out = model(random_rays(12, dtype=torch.float64), training=True)
    assert out.rgb.dtype == torch.float64 and out.disparity.dtype == torch.float64
    total_loss(model, out).backward()
    assert all(p.grad.dtype == torch.float64 for p in model.parameters() if p.grad is not None)


def test_model_upsample_preserves_render_and_optimizer_keeps_working():
    model = tiny()
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    rays = random_rays(24)
    for step in range(5):  # a few steps at the coarsest level
        model.on_train_step(step)
        out = model(rays, training=True)
        opt.zero_grad()
        total_loss(model, out).backward()
        opt.step()
    before = model(rays, training=False)
    model.on_train_step(5)  # level 1 -> 2 (upsample_steps=[5, 10]; no occupancy update yet)
    assert model.level == model.initial_level + 1
    assert all(int(field.level) == model.level for field in model.fields)
    after = model(rays, training=False)
    assert torch.allclose(before.rgb, after.rgb, atol=1e-5)
    assert torch.allclose(before.disparity, after.disparity, atol=1e-5)
    out = model(rays, training=True)
    opt.zero_grad()
    total_loss(model, out).backward()
    opt.step()  # same parameter objects and shapes: the optimiser created at the start still works
    assert torch.isfinite(model(rays, training=False).rgb).all()


def _make_slab(field: TriPlaneField, density_net: torch.nn.Sequential) -> None:
    """Set a field + two-layer head so that raw density = 20 * mean(feature) - 12, the feature being 1
    in the slab |z| < 0.25 (NDC) and 0 elsewhere: density e^8 in the slab, e^-12 outside."""
    with torch.no_grad():
        for planes in field.planes:
            z = torch.linspace(-1, 1, planes.shape[-1])
            bump = (z.abs() < 0.25).float()
            planes.fill_(1.0)
            planes[1] *= bump[:, None]  # xz plane: height axis is z
            planes[2] *= bump[:, None]  # yz plane
        density_net[0].weight.fill_(1.0 / density_net[0].in_features)
        density_net[0].bias.zero_()
        density_net[2].weight.zero_()
        density_net[2].bias.zero_()
        density_net[2].weight[0].fill_(20.0 / density_net[2].in_features)
        density_net[2].bias[0] = -12.0


def _slab_model(**overrides) -> GridBackbone:
    """A tiny model (main density field and proposal) with density only in the slab |z| < 0.25."""
    model = tiny(upsample_steps=[], occupancy_resolution=16, **overrides)
    _make_slab(model.density_field, model.decoder.density_net)
    if model.proposal is not None:
        _make_slab(model.proposal.field, model.proposal.head)
    return model


def test_occupancy_skipping_reduces_evaluations_without_changing_the_image():
    model = _slab_model()
    rays = random_rays(200)
    model.use_occupancy = False
    dense = model(rays, training=False)
    model.use_occupancy = True
    for _ in range(3):
        model.occupancy.update(model.density)
    assert 0.0 < model.occupancy.occupied_fraction() < 0.5
    sparse = model(rays, training=False)
    assert sparse.stats["sampler_evals_per_ray"] < 0.6 * dense.stats["sampler_evals_per_ray"]
    assert sparse.stats["fine_evals_per_ray"] < dense.stats["fine_evals_per_ray"]
    assert (dense.acc > 0.99).all() and (sparse.acc > 0.99).all()
    assert (sparse.rgb - dense.rgb).abs().max() < 0.05
    assert (sparse.disparity - dense.disparity).abs().mean() < 0.02


def test_on_train_step_updates_occupancy_after_warmup():
    model = _slab_model()
    model.occupancy_warmup_steps = 8
    model.on_train_step(4)
    assert int(model.occupancy.num_updates) == 0
    model.on_train_step(8)
    model.on_train_step(9)  # not a multiple of occupancy_update_every
    assert int(model.occupancy.num_updates) == 1
    assert model.occupancy.occupied_fraction() < 0.5


def test_param_groups_and_default_lrs():
    model = tiny()
    groups = model.param_groups()
    assert set(groups) == set(model.default_lrs()) == set(DEFAULT_LRS)
    ids = [id(p) for ps in groups.values() for p in ps]
    assert len(ids) == len(set(ids)) == len(list(model.parameters()))
    field_sampled = tiny(sampler="field")
    assert field_sampled.proposal is None and set(field_sampled.param_groups()) == {"field", "decoder"}
    ids = [id(p) for ps in field_sampled.param_groups().values() for p in ps]
    assert len(ids) == len(set(ids)) == len(list(field_sampled.parameters()))


def test_padded_weights_spread_a_fraction_uniformly():
    weights = torch.tensor([[0.0, 1.0, 0.0, 0.0], [0.2, 0.2, 0.1, 0.0], [0.0, 0.0, 0.0, 0.0]])
    padded = padded_weights(weights, 0.2)
    assert torch.allclose(padded.sum(-1), weights.sum(-1))
    assert torch.allclose(padded[0], torch.tensor([0.05, 0.85, 0.05, 0.05]))
    assert torch.equal(padded[2], torch.zeros(4))
    assert torch.equal(padded_weights(weights, 0.0), weights)


def test_field_sampler_trains_without_a_proposal_grid():
    model = tiny(sampler="field", upsample_steps=[])
    out = model(random_rays(48), training=True)
    assert "proposal_weights" not in out.extras
    losses = model.extra_losses(out, {}, step=0)
    assert set(losses) == {"tv", "distortion"}
    total_loss(model, out).backward()
    for name, params in model.param_groups().items():
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in params), name
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


@pytest.mark.parametrize("sampler", ["proposal", "field"])
def test_slab_renders_opaque_with_either_sampler_and_colour_only_where_it_contributes(sampler):
    model = _slab_model(sampler=sampler)
    rays = random_rays(100)
    out = model(rays, training=False)
    assert (out.acc > 0.99).all()
    # the sampler puts the main samples in the slab; behind it the weights vanish, so the appearance
    # field is read at fewer samples than the density field
    assert out.stats["color_evals_per_ray"] < out.stats["fine_evals_per_ray"]
    model.min_color_weight = 0.0
    every = model(rays, training=False)
    assert every.stats["color_evals_per_ray"] == every.stats["fine_evals_per_ray"]
    assert (every.rgb - out.rgb).abs().max() < 0.01


@pytest.mark.parametrize(
    "key,value",
    [("resolutions", [10]), ("num_samples", 0), ("density_activation", "exp"),
     ("occupancy_alpha_threshold", 1.5), ("upsample_steps", [1, 2, 3, 4]), ("tv_weight", -1.0),
     ("sampler", "nope"), ("pdf_padding", 1.0), ("density_hidden", -1), ("appearance_features", True)],
)
def test_config_errors_name_the_key(key, value):
    with pytest.raises(ConfigError, match=f"backbone.{key}"):
        tiny(**{key: value})


def test_conf_matches_constructor():
    """backbone=grid (conf/backbone/grid.yaml over its schema, GridConfig) is the constructor's defaults."""
    cfg = OmegaConf.to_container(compose(["backbone=grid", "profile=paper"]).backbone, resolve=True)
    assert cfg.pop("_target_") == "dofnerf.backbones.grid.model.GridBackbone"
    model = GridBackbone(scene_info=scene_info(), **cfg)
    assert isinstance(model, GridBackbone)
    # the config is the constructor's defaults, so the fit check (constructor defaults) measures what
    # backbone=grid trains
    defaults = {name: p.default for name, p in inspect.signature(GridBackbone).parameters.items()
                if name != "scene_info"}
    assert set(cfg) == set(defaults)
    def plain(value):  # tuples (nested too) as the lists YAML gives
        return [plain(v) for v in value] if isinstance(value, (tuple, list)) else value

    for key, value in cfg.items():
        assert value == plain(defaults[key]), key


def test_tiny_grid_overfits_a_few_rays_in_400_steps(tmp_path):
    """One 12 x 16 view of the test scene; speed is measured by the benchmarks (docs/benchmarks.md),
    not asserted here."""
    scene = load_plane_scene(tmp_path / "scene", num_views=2, height=12, width=16, focal_px=14.0, holdout=2)
    index = int(scene.train_ids[0])
    rays, target = image_rays(scene, index), scene.images[index].reshape(-1, 3)
    torch.manual_seed(0)
    model = GridBackbone(scene_info=scene_info(scene.num_images), **{**TINY, "upsample_steps": [],
                                                                      "resolutions": [17, 33], "density_features": 8,
                                                                      "appearance_features": 8, "hidden": 32})
    rates = {name: 3.0 * lr for name, lr in model.default_lrs().items()}
    opt = build_optimizer(model, None, TrainConfig(steps=400, pretrain_steps=0, group_lr=rates), lens_lr=0.0,
                          lens_optimizer="adam")
    for step in range(400):
        model.on_train_step(step)
        out = model(rays, training=True)
        loss = (out.rgb - target).square().mean() + sum(model.extra_losses(out, {}, step=step).values())
        opt.zero_grad()
        loss.backward()
        opt.step()
    rendered = model(rays, training=False).rgb
    assert psnr(rendered, target) > 25.0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu():
    model = tiny()
    rays = random_rays(40)
    cpu = model(rays, training=False)
    gpu_model = tiny().cuda()
    out = gpu_model(rays.to("cuda"), training=True)
    total_loss(gpu_model, out).backward()
    gpu = gpu_model(rays.to("cuda"), training=False)
    assert torch.allclose(gpu.rgb.cpu(), cpu.rgb, atol=1e-4)
    assert all(torch.isfinite(p.grad).all() for p in gpu_model.parameters() if p.grad is not None)


# -- the framework's contract and a real training run ---------------------------------------------


@pytest.mark.parametrize("sampler", ["proposal", "field"])
def test_grid_passes_the_backbone_contract(sampler):
    report = check_backbone(lambda info: GridBackbone(scene_info=info, **{**TINY, "sampler": sampler}))
    assert report["train"]["after"] < report["train"]["before"]
    assert report["train_dof"]["after"] < report["train_dof"]["before"]


@pytest.mark.slow
def test_grid_trains_through_both_phases_with_the_dof_plug_in(tmp_path):

    metrics = train_run(compose(smoke_overrides(tmp_path, "backbone=grid")))
    assert metrics["status"] == "finished" and metrics["identity"]["backbone"] == "grid"
    assert metrics["timing_ms"]["pretrain_step_ms"] > 0 and metrics["timing_ms"]["joint_step_ms"] > 0
    assert 0 < metrics["field_evals_per_ray"] and all(0 < v["psnr"] < 100 for v in metrics["views"])
    assert metrics["curve"][-1]["psnr"] != metrics["curve"][0]["psnr"]
