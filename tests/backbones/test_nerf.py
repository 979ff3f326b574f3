"""The built-in NeRF backbone: contract, numerics on hard cases, determinism, chunking, overfitting."""

import inspect

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from dofnerf.api import Rays, RenderOutput, SceneInfo
from dofnerf.config import compose
from dofnerf.backbones.nerf.model import NeRFBackbone
from dofnerf.errors import ConfigError
from dofnerf.ops.volume import alpha_from_density, expected_t, sample_deltas, weights_from_alpha

NDC_SCENE = SceneInfo(ndc=True, near=0.0, far=1.0, ndc_near=1.0, scene_bbox=((-1, -1, -1), (1, 1, 1)), num_images=3)
METRIC_SCENE = SceneInfo(ndc=False, near=1.0, far=5.0, ndc_near=1.0, scene_bbox=((-3, -3, -6), (3, 3, 0)), num_images=3)
TINY = dict(depth=2, width=32, skip=-1, xyz_freqs=4, dir_freqs=2, n_coarse=16, n_fine=16)


def ndc_rays(n, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    o = torch.cat([torch.rand(n, 2, generator=g) * 1.6 - 0.8, -torch.ones(n, 1)], -1)
    d = torch.cat([torch.rand(n, 2, generator=g) * 0.2 - 0.1, 2 * torch.ones(n, 1)], -1)
    v = torch.nn.functional.normalize(torch.cat([d[:, :2], -torch.ones(n, 1)], -1), dim=-1)
    return Rays(o.to(dtype), d.to(dtype), v.to(dtype), torch.zeros(n, dtype=dtype), torch.ones(n, dtype=dtype),
                torch.zeros(n, dtype=torch.int64), ndc=True, ndc_near=1.0)


def metric_rays(n, seed=0):
    # dofnerf.data.rays convention: camera-space z component -1; here a camera rotated about y by
    # 90 degrees (looking down world -x), so the z-depth is t and not t * |d_z|.
    g = torch.Generator().manual_seed(seed)
    d_cam = torch.cat([torch.rand(n, 2, generator=g) * 0.4 - 0.2, -torch.ones(n, 1)], -1)
    rot = torch.tensor([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    d = d_cam @ rot.T
    return Rays(torch.zeros(n, 3), d, torch.nn.functional.normalize(d, dim=-1), torch.full((n,), 1.0),
                torch.full((n,), 5.0), torch.zeros(n, dtype=torch.int64), ndc=False)


def tiny(scene=NDC_SCENE, seed=0, **kw):
    torch.manual_seed(seed)
    return NeRFBackbone(scene_info=scene, **{**TINY, **kw})


def test_paper_shapes_extras_and_stats():
    model = NeRFBackbone(scene_info=NDC_SCENE)
    assert len(model.coarse.layers) == 8 and model.coarse.layers[5].in_features == 256 + 63
    assert model.coarse.color_dir.in_features == 27 and model.coarse.rgb.in_features == 128
    out = model(ndc_rays(3), training=True)
    assert out.rgb.shape == (3, 3) and out.disparity.shape == (3,) and out.acc.shape == (3,)
    assert out.rgb.dtype == torch.float32
    ex = out.extras
    assert ex["coarse_rgb"].shape == (3, 3) and ex["coarse_disparity"].shape == (3,)
    assert ex["weights"].shape == (3, 128) and ex["t_samples"].shape == (3, 128)
    assert ex["coarse_weights"].shape == (3, 64) and ex["coarse_t"].shape == (3, 64)
    assert (ex["t_samples"].diff(dim=-1) >= 0).all()
    assert out.stats["field_evals_per_ray"] == 192.0
    assert set(out.supervised_rgbs()) == {"rgb", "coarse_rgb"}
    assert ((out.rgb >= 0) & (out.rgb <= 1)).all() and ((out.acc >= 0) & (out.acc <= 1 + 1e-5)).all()


def test_coarse_only():
    model = tiny(n_fine=0)
    assert model.fine is None
    out = model(ndc_rays(4))
    assert out.stats["field_evals_per_ray"] == 16.0
    assert "coarse_rgb" not in out.extras and out.extras["weights"].shape == (4, 16)
    assert set(out.supervised_rgbs()) == {"rgb"}


def test_field_evals_counts():
    assert tiny().field_evals_per_ray == 16 + 32
    assert tiny(n_coarse=8, n_fine=24).field_evals_per_ray == 8 + 32


def _kill_density(model):
    with torch.no_grad():
        for field in (model.coarse, model.fine):
            field.density.weight.zero_()
            field.density.bias.fill_(-10.0)  # relu -> 0 everywhere


@pytest.mark.parametrize("training", [False, True])
def test_empty_space_finite_outputs_and_grads(training):
    # acc = 0 on every ray and all-zero coarse weights for the fine PDF.
    model = tiny(raw_noise_std=0.0)
    _kill_density(model)
    rays = ndc_rays(8)
    out = model(rays, training=training)
    assert torch.equal(out.acc, torch.zeros(8)) and torch.equal(out.extras["coarse_weights"], torch.zeros(8, 16))
    assert torch.equal(out.rgb, torch.zeros(8, 3))
    torch.testing.assert_close(out.disparity, torch.zeros(8))  # hit nothing: the far plane, infinitely far
    t = out.extras["t_samples"]
    assert torch.isfinite(t).all() and (t >= 0).all() and (t <= 1).all()
    loss = sum(((v - 0.5) ** 2).mean() for v in out.supervised_rgbs().values()) + out.disparity.sum()
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_metric_rays_disparity_in_range():
    model = tiny(scene=METRIC_SCENE)
    out = model(metric_rays(16))
    assert torch.isfinite(out.disparity).all()
    assert (out.disparity >= 1 / 5 - 1e-6).all() and (out.disparity <= 1 + 1e-6).all()
    _kill_density(model)
    torch.testing.assert_close(model(metric_rays(4)).disparity, torch.full((4,), 0.2))  # hit nothing: far


def test_metric_disparity_is_inverse_camera_depth_of_a_wall():
    # An opaque wall at camera depth 2 (world x = -2 for the rotated camera of metric_rays).
    model = tiny(scene=METRIC_SCENE, n_coarse=256, n_fine=0)
    rays = metric_rays(6)
    t = torch.linspace(1.0, 5.0, 256).expand(6, 256)
    density = torch.where(t >= 2.0, 1e4, 0.0)
    w, _ = weights_from_alpha(alpha_from_density(density, sample_deltas(t, rays.far, rays.directions.norm(dim=-1))))
    disparity = model._disparity(rays, expected_t(w, t, rays.far))
    torch.testing.assert_close(disparity, torch.full((6,), 0.5), atol=1e-2, rtol=0)


def test_eval_deterministic_training_random():
    model = tiny(raw_noise_std=1.0)
    rays = ndc_rays(6)
    a, b = model(rays), model(rays, training=False)
    assert torch.equal(a.rgb, b.rgb) and torch.equal(a.extras["t_samples"], b.extras["t_samples"])
    c = model(rays, training=True)
    assert not torch.equal(a.extras["coarse_t"], c.extras["coarse_t"])
    off = tiny(perturb=False, raw_noise_std=0.0)  # density noise would move the fine samples too
    off.load_state_dict(model.state_dict())
    d = off(rays, training=True)
    torch.testing.assert_close(d.extras["t_samples"], a.extras["t_samples"])  # no jitter; noise only in density


def test_chunked_equals_unchunked():
    big = tiny(chunk=1 << 20)
    small = tiny(chunk=20)  # fewer samples than one ray's 32: one ray per call
    mid = tiny(chunk=100)
    small.load_state_dict(big.state_dict())
    mid.load_state_dict(big.state_dict())
    rays = ndc_rays(9)
    ref = big(rays)
    for m in (small, mid):
        out = m(rays)
        torch.testing.assert_close(out.rgb, ref.rgb)
        torch.testing.assert_close(out.disparity, ref.disparity)
        torch.testing.assert_close(out.extras["weights"], ref.extras["weights"])
    chunked = big.render_rays_chunked(rays, chunk=4)
    torch.testing.assert_close(chunked.rgb, ref.rgb)
    torch.testing.assert_close(chunked.extras["t_samples"], ref.extras["t_samples"])


def test_float64():
    model = tiny().double()
    out = model(ndc_rays(5, dtype=torch.float64), training=True)
    assert out.rgb.dtype == out.disparity.dtype == out.extras["weights"].dtype == torch.float64
    assert torch.isfinite(out.rgb).all()
    out.rgb.sum().backward()


def test_gradients_reach_both_networks_and_param_groups():
    model = tiny()
    out = model(ndc_rays(16), training=True)
    sum(v.sum() for v in out.supervised_rgbs().values()).backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.coarse.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.fine.parameters())
    groups = model.param_groups()
    assert list(groups) == ["field"]
    assert {id(p) for p in groups["field"]} == {id(p) for p in model.parameters()}
    assert model.extra_losses(out, {}, step=0) == {}


def test_tiny_nerf_overfits_constant_colour():
    torch.manual_seed(0)
    model = tiny()
    rays = ndc_rays(64, seed=1)
    target = torch.tensor([0.9, 0.2, 0.4]).expand(64, 3)
    opt = torch.optim.Adam(model.parameters(), lr=5e-3)
    losses = []
    for _ in range(100):
        out = model(rays, training=True)
        loss = sum(((v - target) ** 2).mean() for v in out.supervised_rgbs().values())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.02 * losses[0], (losses[0], losses[-1])  # speed: the benchmarks, not a test
    torch.testing.assert_close(model(rays).rgb, target, atol=0.05, rtol=0)


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="density_activation"):
        tiny(density_activation="exp")
    with pytest.raises(ConfigError, match="n_coarse"):
        tiny(n_coarse=2)
    with pytest.raises(ConfigError, match="width"):
        tiny(width=0)


@pytest.mark.parametrize("activation", ["softplus", "trunc_exp"])
def test_other_density_activations_render(activation):
    out = tiny(density_activation=activation)(ndc_rays(4), training=True)
    assert torch.isfinite(out.rgb).all() and torch.isfinite(out.disparity).all()


def test_yaml_instantiates_with_the_constructor_defaults():
    """backbone=nerf (conf/backbone/nerf.yaml over its schema, NeRFConfig; no backbone_profile) is the
    constructor's defaults."""
    cfg = compose(["backbone=nerf", "profile=paper"]).backbone  # paper: no backbone_profile for nerf
    params = inspect.signature(NeRFBackbone.__init__).parameters
    defaults = {k: p.default for k, p in params.items() if k not in ("self", "scene_info")}
    assert {k: v for k, v in cfg.items() if k != "_target_"} == defaults
    # scene_info must be passed after instantiation (_partial_): Hydra would turn a dataclass kwarg
    # into a structured config, and OmegaConf rejects SceneInfo's nested tuple annotation.
    build = instantiate(cfg, _partial_=True, depth=2, width=16, n_coarse=4, n_fine=4)
    model = build(scene_info=NDC_SCENE)
    assert isinstance(model, NeRFBackbone) and model.scene_info is NDC_SCENE
    assert isinstance(model(ndc_rays(2)), RenderOutput)


def _reference_field(field, xyz_enc, dir_enc):
    """NeRF's MLP written out literally: per-sample [feature, dir_enc] concatenation, out-of-place ops."""
    r, s, _ = xyz_enc.shape
    h = xyz_enc
    for i, layer in enumerate(field.layers):
        h = torch.relu(h @ layer.weight.T + layer.bias)
        if i == field.skip:
            h = torch.cat([xyz_enc, h], -1)
    sigma = (h @ field.density.weight.T + field.density.bias)[..., 0]
    feat = h @ field.feature.weight.T + field.feature.bias
    w_view = torch.cat([field.color_feature.weight, field.color_dir.weight], dim=1)  # (W/2, W + Dd)
    v = torch.relu(torch.cat([feat, dir_enc[:, None].expand(r, s, -1)], -1) @ w_view.T + field.color_dir.bias)
    return sigma, torch.sigmoid(v @ field.rgb.weight.T + field.rgb.bias)


def test_field_matches_literal_nerf_mlp_float64():
    model = tiny(skip=0, depth=3).double()
    field = model.coarse
    g = torch.Generator().manual_seed(0)
    xyz = torch.randn(3, 5, 27, generator=g, dtype=torch.float64)
    dirs = torch.randn(3, 15, generator=g, dtype=torch.float64)
    sigma, rgb = field(xyz, field.direction_term(dirs))
    sigma_ref, rgb_ref = _reference_field(field, xyz, dirs)
    torch.testing.assert_close(sigma, sigma_ref)
    torch.testing.assert_close(rgb, rgb_ref)
    params = list(field.parameters())
    grads = torch.autograd.grad((sigma * 0.3).sum() + rgb.pow(2).sum(), params)
    grads_ref = torch.autograd.grad((sigma_ref * 0.3).sum() + rgb_ref.pow(2).sum(), params)
    for a, b in zip(grads, grads_ref):
        torch.testing.assert_close(a, b)


def test_autocast_bf16_mlp_keeps_rendering_in_float32():
    model = tiny()
    rays = ndc_rays(8)
    ref = model(rays)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(rays)
    for v in (out.rgb, out.disparity, out.acc, out.extras["weights"], out.extras["coarse_rgb"]):
        assert v.dtype == torch.float32 and torch.isfinite(v).all()
    torch.testing.assert_close(out.rgb, ref.rgb, atol=0.03, rtol=0)


def test_without_viewdirs_ignores_directions():
    model = tiny(use_viewdirs=False)
    rays = ndc_rays(5)
    out = model(rays)
    rays.viewdirs = -rays.viewdirs
    torch.testing.assert_close(model(rays).rgb, out.rgb)
    assert torch.isfinite(out.rgb).all() and out.rgb.shape == (5, 3)
    view = tiny()
    a = view(rays)
    rays.viewdirs = -rays.viewdirs
    assert not torch.allclose(view(rays).rgb, a.rgb)


def test_skip_layer_sees_the_encoded_input():
    model = tiny(depth=3, skip=1)
    assert [layer.in_features for layer in model.coarse.layers] == [27, 32, 32 + 27]
    last = tiny(depth=2, skip=1)  # skip after the last layer: the heads see the encoded input
    assert last.coarse.density.in_features == 32 + 27
    assert torch.isfinite(last(ndc_rays(3)).rgb).all()
