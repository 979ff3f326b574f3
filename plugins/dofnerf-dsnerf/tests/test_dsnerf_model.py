"""DSNeRFBackbone: the backbone contract (dofnerf.testing), the depth loss against its reference, its
numerical guards, and its config."""

import pytest
import torch

torch.set_num_threads(1)

from dofnerf.data.samplers import ds_nerf_weights  # noqa: E402
from dofnerf.errors import ConfigError  # noqa: E402
from dofnerf.testing import DEFAULT_SCENE, BackboneContract, make_random_rays, synthetic_batch_entry  # noqa: E402
from dofnerf_dsnerf.model import (  # noqa: E402
    DEPTH_LAMBDA,
    SIGMA_MIN_RELATIVE,
    DSNeRFBackbone,
    depth_mse_loss,
    depth_mse_loss_reference,
    point_sigma,
    ray_termination_loss,
    ray_termination_loss_reference,
    relative_error_from_weight,
    target_distribution,
)

TINY = dict(depth=2, width=32, skip=-1, xyz_freqs=4, dir_freqs=2, n_coarse=16, n_fine=16)


def tiny(**kw):
    torch.manual_seed(0)
    return DSNeRFBackbone(scene_info=DEFAULT_SCENE, **{**TINY, **kw})


class TestDSNeRFContract(BackboneContract):
    @staticmethod
    def make_backbone(scene_info):
        return DSNeRFBackbone(scene_info=scene_info, **TINY)


def _random_problem(m=5, s=9, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    t = torch.sort(torch.rand(m, s, generator=g, dtype=dtype), dim=-1).values
    w = torch.softmax(torch.randn(m, s, generator=g, dtype=dtype), -1) * 0.9
    far = torch.ones(m, dtype=dtype)
    target = torch.rand(m, generator=g, dtype=dtype) * 0.8 + 0.1
    point_w = ds_nerf_weights(torch.rand(m, generator=g, dtype=dtype) + 0.1)
    sigma = point_sigma(point_w, 0.05)
    return w, t, far, target, point_w, sigma


def test_loss_matches_reference():
    for seed in range(3):
        args = _random_problem(seed=seed)
        fast = ray_termination_loss(*args)
        ref = ray_termination_loss_reference(*args)
        assert torch.allclose(fast, ref, rtol=1e-10, atol=1e-12)


def test_mse_loss_matches_reference_and_hand_value():
    for seed in range(3):
        w, t, _, target, point_w, _ = _random_problem(seed=seed)
        assert torch.allclose(depth_mse_loss(w, t, target, point_w), depth_mse_loss_reference(w, t, target, point_w),
                              rtol=1e-10, atol=1e-12)
    # two rays by hand: t_hat = 0.5*0.2 + 0.5*0.6 = 0.4 (target 0.3, c = 2) and t_hat = 0.8 (target 0.8, c = 1)
    w = torch.tensor([[0.5, 0.5], [0.0, 1.0]], dtype=torch.float64)
    t = torch.tensor([[0.2, 0.6], [0.1, 0.8]], dtype=torch.float64)
    loss = depth_mse_loss(w, t, torch.tensor([0.3, 0.8], dtype=torch.float64), torch.tensor([2.0, 1.0], dtype=torch.float64))
    assert float(loss) == pytest.approx((2.0 * 0.1**2 + 0.0) / 2)


def test_loss_gradcheck():
    w, t, far, target, point_w, sigma = _random_problem(m=3, s=5)
    w = w.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: ray_termination_loss(x, t, far, target, point_w, sigma), (w,))


def test_loss_prefers_termination_at_the_target():
    t = torch.linspace(0, 0.95, 20, dtype=torch.float64)[None]
    far, target = torch.ones(1, dtype=torch.float64), torch.tensor([0.5], dtype=torch.float64)
    pw, sigma = torch.ones(1, dtype=torch.float64), torch.tensor([0.05], dtype=torch.float64)
    losses = []
    for k in range(20):
        w = torch.full((1, 20), 1e-3, dtype=torch.float64)
        w[0, k] = 0.98
        losses.append(float(ray_termination_loss(w, t, far, target, pw, sigma)))
    best = min(range(20), key=lambda k: losses[k])
    assert abs(float(t[0, best]) - 0.5) <= 0.05 + 1e-9
    assert losses[0] > losses[best] and losses[-1] > losses[best]
    # the target distribution is a normalised Gaussian around the target
    g = target_distribution(t, far, target, sigma)
    assert torch.allclose(g.sum(-1), torch.ones(1, dtype=torch.float64))
    assert abs(float((g * t).sum()) - 0.5) < 0.02


def test_relative_error_inverts_the_ds_nerf_weight_and_sigma_floor():
    error = torch.tensor([0.0, 0.5, 1.0, 2.0, 3.0], dtype=torch.float64)
    r = relative_error_from_weight(ds_nerf_weights(error))
    assert torch.allclose(r, error / error.mean(), atol=1e-7)
    sigma = point_sigma(ds_nerf_weights(error), 0.02)
    assert float(sigma[0]) == pytest.approx(0.02 * SIGMA_MIN_RELATIVE)  # zero error: floored width
    # constant error (ground-truth points): every width is exactly sigma
    assert torch.allclose(point_sigma(ds_nerf_weights(torch.full((4,), 0.5)), 0.02), torch.full((4,), 0.02))


def test_numerical_guards_zero_weights_and_underflowed_point_weight():
    w, t, far, target, point_w, sigma = _random_problem(m=3, s=6)
    w = w.clone()
    w[0] = 0.0  # a ray that hit nothing: log(0) guarded by LOG_WEIGHT_EPS
    w.requires_grad_(True)
    point_w = point_w.clone()
    point_w[1] = 0.0  # an underflowed DS-NeRF weight: relative error guarded by MIN_POINT_WEIGHT
    sigma = point_sigma(point_w, 0.05)
    assert torch.isfinite(sigma).all()
    loss = ray_termination_loss(w, t, far, target, point_w, sigma)
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(w.grad).all()
    # a target far from every sample still gives a proper distribution (mass on the nearest samples)
    g = target_distribution(t, far, torch.full((3,), 5.0, dtype=t.dtype), torch.full((3,), 1e-3, dtype=t.dtype))
    assert torch.isfinite(g).all() and torch.allclose(g.sum(-1), torch.ones(3, dtype=t.dtype))


def test_extra_losses_terms_lambda_and_subsetting():
    model = tiny().train()
    batch = {"sparse_depth": synthetic_batch_entry("sparse_depth", DEFAULT_SCENE, n=24)}
    torch.manual_seed(5)
    losses = model.extra_losses(None, batch, step=0)
    assert set(losses) == {"depth", "depth_coarse"}
    assert all(v.dim() == 0 and torch.isfinite(v) and v > 0 for v in losses.values())
    double = tiny(depth_lambda=2 * DEPTH_LAMBDA, coarse_lambda=0.0).train()
    torch.manual_seed(5)
    losses2 = double.extra_losses(None, batch, step=0)
    assert set(losses2) == {"depth"}
    assert torch.allclose(losses2["depth"], 2 * losses["depth"])
    sub = tiny(max_depth_rays=8).train()
    calls = []
    original = sub.forward
    sub.forward = lambda rays, training=False: calls.append(len(rays)) or original(rays, training=training)
    sub.extra_losses(None, batch, step=0)
    assert calls == [8]
    with pytest.raises(ConfigError, match="sparse_depth"):
        model.extra_losses(None, {}, step=0)


@pytest.mark.parametrize("depth_loss", ["mse", "kl"])
def test_depth_loss_alone_pulls_the_rendered_depth_to_the_target(depth_loss):
    model = tiny(coarse_lambda=0.0, perturb=False, depth_loss=depth_loss).train()
    entry = synthetic_batch_entry("sparse_depth", DEFAULT_SCENE, n=32)
    entry["t"] = torch.full((32,), 0.25)
    batch = {"sparse_depth": entry}

    def gap():
        with torch.no_grad():
            out = model(entry["rays"], training=False)
            t_hit = 1.0 - out.disparity * DEFAULT_SCENE.ndc_near  # NDC: disparity = (1 - t) / n
            return float((t_hit - 0.25).abs().mean())

    before = gap()
    opt = torch.optim.Adam(model.parameters(), lr=5e-3)
    for step in range(40):
        loss = model.extra_losses(None, batch, step=step)["depth"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert gap() < 0.5 * before


def test_config_composes_and_instantiates():
    from dofnerf.config import compose, instantiate

    cfg = compose(["backbone=dsnerf", "profile=smoke"])
    model = instantiate(cfg.backbone, "backbone", scene_info=DEFAULT_SCENE)
    assert type(model) is DSNeRFBackbone and model.required_batch_keys == ("sparse_depth",)
    assert model.depth_lambda == 0.1 and model.coarse_lambda == 0.1 and model.max_depth_rays == 32
    assert model.depth_loss == "mse"  # the released code's LLFF setting
    assert model.n_coarse == 8 and model.n_fine == 8  # the NeRF smoke sizes, inherited
    cfg = compose(["backbone=dsnerf", "profile=paper"])
    assert cfg.backbone.n_coarse == 64 and cfg.backbone.depth == 8 and cfg.backbone.max_depth_rays is None


@pytest.mark.parametrize("bad", [dict(depth_lambda=-1.0), dict(sigma=0.0), dict(max_depth_rays=0), dict(coarse_lambda="x"),
                                 dict(depth_loss="l1")])
def test_bad_config_values(bad):
    with pytest.raises(ConfigError, match=f"backbone.{next(iter(bad))}="):
        tiny(**bad)


def test_renders_like_nerf_at_the_same_seed():
    from dofnerf.backbones.nerf.model import NeRFBackbone

    torch.manual_seed(0)
    nerf = NeRFBackbone(scene_info=DEFAULT_SCENE, **TINY).eval()
    rays = make_random_rays(DEFAULT_SCENE, 16)
    assert torch.equal(tiny().eval()(rays).rgb, nerf(rays).rgb)


# --- the depth loss on the grid backbone (backbone=dsgrid) ------------------------------------------

GRID_TINY = dict(resolutions=[9, 17], base_resolution=5, upsample_steps=[], density_features=4, appearance_features=4,
                 density_hidden=8, hidden=16, dir_freqs=1, num_coarse_samples=16, num_samples=8,
                 level_sample_fractions=[], occupancy=False, tv_weight=1e-3)


def tiny_grid(**kw):
    from dofnerf_dsnerf.model import DSGridBackbone

    torch.manual_seed(0)
    return DSGridBackbone(scene_info=DEFAULT_SCENE, **{**GRID_TINY, **kw})


class TestDSGridContract(BackboneContract):
    @staticmethod
    def make_backbone(scene_info):
        from dofnerf_dsnerf.model import DSGridBackbone

        return DSGridBackbone(scene_info=scene_info, **GRID_TINY)


def test_grid_extra_losses_keep_the_grid_terms_and_add_the_depth_loss():
    from dofnerf.backbones.grid.model import GridBackbone

    model = tiny_grid().train()
    batch = {"sparse_depth": synthetic_batch_entry("sparse_depth", DEFAULT_SCENE, n=16)}
    rays = make_random_rays(DEFAULT_SCENE, 8)
    out = model(rays, training=True)
    own = GridBackbone.extra_losses(model, out, batch, step=0)
    losses = model.extra_losses(out, batch, step=0)
    assert {"tv", "distortion"} <= set(own) and set(losses) == set(own) | {"depth"}  # no depth_coarse: no coarse net
    assert all(torch.equal(losses[k], own[k]) for k in own) and torch.isfinite(losses["depth"]) and losses["depth"] > 0
    losses["depth"].backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())
    with pytest.raises(ConfigError, match="sparse_depth"):
        model.extra_losses(out, {}, step=0)


@pytest.mark.parametrize("depth_loss", ["mse", "kl"])
def test_grid_depth_loss_alone_pulls_the_rendered_depth_to_the_target(depth_loss):
    model = tiny_grid(perturb=False, depth_loss=depth_loss, tv_weight=0.0).train()
    entry = synthetic_batch_entry("sparse_depth", DEFAULT_SCENE, n=32)
    entry["t"] = torch.full((32,), 0.25)
    batch = {"sparse_depth": entry}

    def gap():
        with torch.no_grad():
            out = model(entry["rays"], training=False)
            t_hit = 1.0 - out.disparity * DEFAULT_SCENE.ndc_near  # NDC: disparity = (1 - t) / n
            return float((t_hit - 0.25).abs().mean())

    before = gap()
    opt = torch.optim.Adam(model.parameters(), lr=2e-2)
    for step in range(60):
        loss = model.depth_losses(batch)["depth"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert gap() < 0.5 * before, (before, gap())


def test_grid_config_composes_and_renders_like_the_grid():
    from dofnerf.backbones.grid.model import GridBackbone
    from dofnerf.config import compose, instantiate
    from dofnerf_dsnerf.model import DSGridBackbone

    cfg = compose(["backbone=dsgrid", "profile=smoke"])
    model = instantiate(cfg.backbone, "backbone", scene_info=DEFAULT_SCENE)
    assert type(model) is DSGridBackbone and model.required_batch_keys == ("sparse_depth",)
    assert model.depth_lambda == 0.1 and model.max_depth_rays == 32 and model.depth_loss == "mse"
    assert list(cfg.backbone.resolutions) == [17, 33]  # the grid smoke sizes, inherited
    bench = compose(["backbone=dsgrid", "profile=bench"])
    assert bench.backbone.max_depth_rays == 128 and bench.train.steps == compose(["backbone=grid", "profile=bench"]).train.steps
    with pytest.raises(ConfigError, match="backbone.sigma="):
        tiny_grid(sigma=-1.0)
    torch.manual_seed(0)
    grid = GridBackbone(scene_info=DEFAULT_SCENE, **GRID_TINY).eval()
    rays = make_random_rays(DEFAULT_SCENE, 16)
    assert torch.equal(tiny_grid().eval()(rays).rgb, grid(rays).rgb)
