"""The backbone contract, as checks a plugin runs in its own tests.

Every check takes a ``factory``: a callable ``factory(scene_info) -> Backbone`` that builds a *small*
instance (a few layers, a few samples per ray: the checks run on CPU in seconds), and raises
``AssertionError`` with a message naming the check and what was wrong. :func:`check_backbone` runs
them all; :class:`BackboneContract` turns them into pytest tests::

    from dofnerf.testing import BackboneContract

    class TestMyBackbone(BackboneContract):
        @staticmethod
        def make_backbone(scene_info):
            return MyBackbone(scene_info=scene_info, width=16)

What is checked (against :mod:`dofnerf.api`):

- ``forward`` on CPU float32 rays gives a :class:`RenderOutput` with rgb (N, 3) in [0, 1],
  disparity (N,) finite and >= 0, acc (N,) in [0, 1], every extra's first dimension N (so
  ``RenderOutput.cat`` works), every extra ending in ``_rgb`` (N, 3), stats plain floats;
- gradients of a photometric loss reach the parameters and are finite;
- ``param_groups()`` covers every trainable parameter exactly once (no parameter in two groups, none
  left out, no frozen one);
- evaluation is deterministic: two ``training=False`` renders of the same rays are identical, and the
  chunked render (``render_rays_chunked``) equals one unchunked render;
- ``render_rays_inference`` (inference mode) equals the chunked render, returns ordinary tensors, and
  a training step still works after it (no tensor made in inference mode kept for training);
- a smoke training step (Adam over the parameter groups, photometric loss plus ``extra_losses``) lowers
  the loss on a fixed batch, without and with the DoF plug-in (lens parameters + scatter head over a
  patch, :func:`dofnerf.ops.scatter.scatter_defocus`); with DoF, gradients also reach the lens.

Backbones that declare ``required_batch_keys`` get synthetic entries from :func:`synthetic_batch_entry`
(``"sparse_depth"`` is built in), or pass ``extra_batch=`` their own.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Optional

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from dofnerf.api import Backbone, Rays, RenderOutput, SceneInfo
from dofnerf.data.rays import grid_pixels, make_rays
from dofnerf.dof.head import ScatterHead
from dofnerf.dof.lens import LensParams

Factory = Callable[[SceneInfo], Backbone]

RGB_TOLERANCE = 1e-5
"""Slack on the [0, 1] range checks of rgb and acc (float32 rounding of composited sums)."""

CHUNK_ATOL = 1e-5
"""Largest |chunked - unchunked| allowed (float32 matmuls may block differently by batch size)."""

DEFAULT_SCENE = SceneInfo(
    ndc=True, near=0.0, far=1.0, ndc_near=1.0, scene_bbox=((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)), num_images=4
)
"""A forward-facing NDC scene of 4 images (what the built-in scenes look like to a backbone)."""

PATCH = 8
"""Side of the patch in the DoF training step (pixels)."""


# ---------------------------------------------------------------------------------------------------
# inputs


def make_camera_rays(
    scene_info: SceneInfo = DEFAULT_SCENE,
    *,
    height: int = PATCH,
    width: int = PATCH,
    image_index: int = 0,
    focal_px: Optional[float] = None,
    shift: tuple[float, float] = (0.0, 0.0),
    dtype: torch.dtype = torch.float32,
) -> Rays:
    """All rays of a ``height`` x ``width`` camera looking down -z from (shift, 0), row-major.

    NDC rays when ``scene_info.ndc`` (through :func:`dofnerf.data.rays.make_rays`), else metric rays
    on [near, far].
    """
    pose = torch.eye(3, 4, dtype=dtype)
    pose[0, 3], pose[1, 3] = float(shift[0]), float(shift[1])
    pixels = grid_pixels(height, width)
    ids = torch.full((pixels.shape[0],), int(image_index), dtype=torch.int64)
    return make_rays(
        pose, pixels, ids, height=height, width=width, focal_px=float(focal_px or 1.2 * width),
        ndc=scene_info.ndc, ndc_near=scene_info.ndc_near, near=scene_info.near, far=scene_info.far,
    )


def make_random_rays(scene_info: SceneInfo = DEFAULT_SCENE, n: int = 64, *, seed: int = 0) -> Rays:
    """``n`` rays of random pixels of a 32 x 24 camera at random small offsets, random image indices."""
    g = torch.Generator().manual_seed(seed)
    pixels = torch.stack([torch.randint(0, 32, (n,), generator=g), torch.randint(0, 24, (n,), generator=g)], -1)
    poses = torch.eye(3, 4).repeat(n, 1, 1)
    poses[:, :2, 3] = torch.rand(n, 2, generator=g) * 0.2 - 0.1
    ids = torch.randint(0, scene_info.num_images, (n,), generator=g)
    return make_rays(
        poses, pixels, ids, height=24, width=32, focal_px=30.0,
        ndc=scene_info.ndc, ndc_near=scene_info.ndc_near, near=scene_info.near, far=scene_info.far,
    )


def target_colours(rays: Rays) -> Tensor:
    """A smooth, deterministic colour per ray (N, 3) in [0.1, 0.9] (a learnable target)."""
    x, y = rays.viewdirs[:, 0], rays.viewdirs[:, 1]
    return 0.5 + 0.4 * torch.stack([torch.sin(6 * x), torch.cos(5 * y), torch.sin(4 * (x + y))], dim=-1)


def synthetic_batch_entry(key: str, scene_info: SceneInfo, *, n: int = 32, seed: int = 0) -> Any:
    """A synthetic value for a ``required_batch_keys`` entry.

    ``"sparse_depth"``: the dict of :class:`dofnerf.data.samplers.SparseDepthSampler` (rays, depth, t,
    weight, image_index, pixel) with targets at ray parameter 0.3 .. 0.7 of [near, far] and DS-NeRF
    weights around 0.74 (the weight at the mean error). Other keys raise: pass ``extra_batch=``.
    """
    if key != "sparse_depth":
        raise AssertionError(
            f"required batch key {key!r} has no synthetic value in dofnerf.testing; pass extra_batch={{{key!r}: ...}}"
        )
    rays = make_random_rays(scene_info, n, seed=seed + 1)
    g = torch.Generator().manual_seed(seed + 2)
    frac = 0.3 + 0.4 * torch.rand(n, generator=g)
    t = rays.near + frac * (rays.far - rays.near)
    depth = ndc_t_to_depth(t, scene_info.ndc_near) if rays.ndc else t.clone()
    weight = 2.0 * torch.exp(-(0.5 + torch.rand(n, generator=g)) ** 2)
    return {
        "rays": rays,
        "depth": depth,
        "t": t,
        "weight": weight,
        "image_index": rays.image_index.clone(),
        "pixel": torch.zeros(n, 2),
    }


def ndc_t_to_depth(t: Tensor, ndc_near: float) -> Tensor:
    """Camera depth of NDC ray parameter t: z = n / (1 - t) (t < 1)."""
    return ndc_near / (1.0 - t)


def _extra_batch(backbone: Backbone, scene_info: SceneInfo, extra_batch: Optional[Mapping[str, Any]]) -> dict:
    out = dict(extra_batch or {})
    for key in getattr(backbone, "required_batch_keys", ()):
        if key not in out:
            out[key] = synthetic_batch_entry(key, scene_info)
    return out


# ---------------------------------------------------------------------------------------------------
# checks


def _fail(check: str, message: str) -> None:
    raise AssertionError(f"[{check}] {message}")


def check_output(out: Any, n: int, *, check: str = "output") -> RenderOutput:
    """The RenderOutput contract for ``n`` rays (see the module docstring)."""
    if not isinstance(out, RenderOutput):
        _fail(check, f"forward returned {type(out).__name__}; expected dofnerf.api.RenderOutput")
    for name, shape in (("rgb", (n, 3)), ("disparity", (n,)), ("acc", (n,))):
        value = getattr(out, name)
        if not isinstance(value, Tensor) or tuple(value.shape) != shape:
            _fail(check, f"{name} has shape {tuple(getattr(value, 'shape', ()))}; expected {shape}")
        if value.dtype != torch.float32:
            _fail(check, f"{name} is {value.dtype}; expected torch.float32 for float32 rays")
        if value.device.type != "cpu":
            _fail(check, f"{name} is on {value.device}; expected the rays' device (cpu)")
        if not torch.isfinite(value).all():
            _fail(check, f"{name} has NaN or inf values")
    if (out.rgb < -RGB_TOLERANCE).any() or (out.rgb > 1 + RGB_TOLERANCE).any():
        _fail(check, f"rgb outside [0, 1]: [{float(out.rgb.min())}, {float(out.rgb.max())}]")
    if (out.acc < -RGB_TOLERANCE).any() or (out.acc > 1 + RGB_TOLERANCE).any():
        _fail(check, f"acc outside [0, 1]: [{float(out.acc.min())}, {float(out.acc.max())}]")
    if (out.disparity < 0).any():
        _fail(check, f"disparity is negative (min {float(out.disparity.min())}); expected inverse depth >= 0")
    for key, value in out.extras.items():
        if not isinstance(value, Tensor) or value.dim() < 1 or value.shape[0] != n:
            _fail(check, f"extras[{key!r}] has shape {tuple(getattr(value, 'shape', ()))}; expected first dimension {n}")
        if key.endswith("_rgb") and tuple(value.shape) != (n, 3):
            _fail(check, f"extras[{key!r}] is supervised as a colour and must be ({n}, 3), got {tuple(value.shape)}")
    for key, value in out.stats.items():
        if not isinstance(value, float) or not math.isfinite(value):
            _fail(check, f"stats[{key!r}] = {value!r}; expected a finite plain float")
    return out


def check_forward(factory: Factory, scene_info: SceneInfo = DEFAULT_SCENE, *, n: int = 48) -> None:
    """Shapes, dtypes, device and ranges in training and evaluation mode; forward/param-groups exist."""
    torch.manual_seed(0)
    backbone = factory(scene_info)
    if not isinstance(backbone, Backbone):
        _fail("forward", f"factory returned {type(backbone).__name__}; expected a dofnerf.api.Backbone subclass")
    rays = make_random_rays(scene_info, n)
    for training in (True, False):
        backbone.train(training)
        out = backbone(rays, training=training)
        check_output(out, n, check=f"forward(training={training})")


def check_gradients(factory: Factory, scene_info: SceneInfo = DEFAULT_SCENE, *, n: int = 48) -> None:
    """A photometric loss on every supervised colour gives finite gradients, reaching some parameters."""
    torch.manual_seed(0)
    backbone = factory(scene_info).train()
    rays = make_random_rays(scene_info, n)
    out = backbone(rays, training=True)
    target = target_colours(rays)
    loss = sum(F.mse_loss(v, target) for v in out.supervised_rgbs().values())
    loss.backward()
    params = [(name, p) for name, p in backbone.named_parameters() if p.requires_grad]
    if not params:
        _fail("gradients", "the backbone has no trainable parameters")
    reached = 0
    for name, p in params:
        if p.grad is None:
            continue
        if not torch.isfinite(p.grad).all():
            _fail("gradients", f"gradient of {name} has NaN or inf")
        reached += int(p.grad.abs().sum() > 0)
    if reached == 0:
        _fail("gradients", "no parameter received a non-zero gradient from the photometric loss")


def check_param_groups(factory: Factory, scene_info: SceneInfo = DEFAULT_SCENE) -> dict[str, int]:
    """``param_groups()`` covers every trainable parameter exactly once; returns {group: count}."""
    backbone = factory(scene_info)
    groups = backbone.param_groups()
    if not isinstance(groups, dict) or not groups:
        _fail("param_groups", f"param_groups() returned {groups!r}; expected a non-empty dict name -> parameters")
    names = {id(p): name for name, p in backbone.named_parameters()}
    seen: dict[int, str] = {}
    for group, params in groups.items():
        if not isinstance(group, str):
            _fail("param_groups", f"group name {group!r} is not a string")
        for p in params:
            if not isinstance(p, nn.Parameter) or id(p) not in names:
                _fail("param_groups", f"group {group!r} holds something that is not a parameter of the backbone")
            if not p.requires_grad:
                _fail("param_groups", f"group {group!r} holds frozen parameter {names[id(p)]}")
            if id(p) in seen:
                _fail("param_groups", f"parameter {names[id(p)]} is in groups {seen[id(p)]!r} and {group!r}")
            seen[id(p)] = group
    missing = [name for name, p in backbone.named_parameters() if p.requires_grad and id(p) not in seen]
    if missing:
        _fail("param_groups", f"trainable parameters in no group: {', '.join(missing[:5])}")
    return {group: len(params) for group, params in groups.items()}


def check_eval_determinism(factory: Factory, scene_info: SceneInfo = DEFAULT_SCENE, *, n: int = 40, chunk: int = 7) -> None:
    """Two evaluation renders are identical; ``render_rays_chunked`` equals one unchunked render."""
    torch.manual_seed(0)
    backbone = factory(scene_info).eval()
    rays = make_random_rays(scene_info, n, seed=3)
    with torch.no_grad():
        torch.manual_seed(1)
        first = backbone(rays, training=False)
        torch.manual_seed(2)
        second = backbone(rays, training=False)
        chunked = backbone.render_rays_chunked(rays, chunk=chunk)
    for name in ("rgb", "disparity", "acc"):
        a, b, c = getattr(first, name), getattr(second, name), getattr(chunked, name)
        if not torch.equal(a, b):
            _fail("eval_determinism", f"{name} differs between two training=False renders (max |diff| {float((a - b).abs().max())})")
        diff = float((a - c).abs().max())
        if diff > CHUNK_ATOL:
            _fail("chunked_render", f"{name}: render_rays_chunked(chunk={chunk}) differs from one render by {diff}")


def check_inference_render(factory: Factory, scene_info: SceneInfo = DEFAULT_SCENE, *, n: int = 40, chunk: int = 7,
                           extra_batch: Optional[Mapping[str, Any]] = None) -> None:
    """``render_rays_inference`` equals ``render_rays_chunked`` and returns ordinary tensors, and a training
    step (forward, extra losses, backward) works after it: the framework renders test views and the lens
    search's evidence that way between training steps, so a backbone that kept a tensor made during an
    inference-mode forward (a lazily filled cache) would fail here, not in the middle of a run."""
    torch.manual_seed(0)
    backbone = factory(scene_info).eval()
    rays = make_random_rays(scene_info, n, seed=3)
    got = backbone.render_rays_inference(rays, chunk=chunk)  # first: a cache would be made in inference mode
    with torch.no_grad():
        expected = backbone.render_rays_chunked(rays, chunk=chunk)
    for name in ("rgb", "disparity", "acc"):
        a, b = getattr(got, name), getattr(expected, name)
        if a.is_inference():
            _fail("inference_render", f"render_rays_inference returned {name} as an inference tensor")
        diff = float((a - b).abs().max())
        if diff > CHUNK_ATOL:
            _fail("inference_render", f"{name}: render_rays_inference differs from render_rays_chunked by {diff}")
    backbone.train()
    train_rays = make_camera_rays(scene_info, image_index=1)
    extra = _extra_batch(backbone, scene_info, extra_batch)
    try:
        parts = _training_step_losses(backbone, train_rays, target_colours(train_rays), extra, 0)
        sum(parts.values()).backward()
    except RuntimeError as error:
        _fail("inference_render", f"a training step after render_rays_inference failed: {error}")


def _training_step_losses(backbone: Backbone, rays: Rays, target: Tensor, extra: dict, step: int, dof=None) -> dict:
    out = backbone(rays, training=backbone.training)
    colours = out.supervised_rgbs()
    if dof is not None:
        head, lens, height, width, image_index = dof
        stacked = {k: v.reshape(1, height, width, 3) for k, v in colours.items()}
        index = torch.tensor([image_index])
        blurred, _, _ = head(stacked, out.disparity.reshape(1, height, width), lens.K(index), lens.focus_disparity(index))
        colours = {k: v.reshape(-1, 3) for k, v in blurred.items()}
    parts = {name: F.mse_loss(pred, target) for name, pred in colours.items()}
    batch = {"rays": rays, "rgb": target, **extra}
    extras = backbone.extra_losses(out, batch, step=step)
    if not isinstance(extras, dict):
        _fail("training_step", f"extra_losses returned {type(extras).__name__}; expected a dict name -> scalar tensor")
    for name, value in extras.items():
        if not isinstance(value, Tensor) or value.dim() != 0 or not torch.isfinite(value):
            _fail("training_step", f"extra loss {name!r} = {value!r}; expected a finite scalar tensor")
        parts[f"extra/{name}"] = value
    return parts


def check_training_step(
    factory: Factory,
    scene_info: SceneInfo = DEFAULT_SCENE,
    *,
    dof: bool = False,
    steps: int = 12,
    lr: float = 5e-3,
    extra_batch: Optional[Mapping[str, Any]] = None,
) -> dict[str, float]:
    """A few Adam steps on a fixed batch (one PATCH x PATCH patch) lower the loss.

    With ``dof``: the rendered patch is scattered by a :class:`~dofnerf.dof.head.ScatterHead` with
    per-image :class:`~dofnerf.dof.lens.LensParams` (K = 2 pixels per unit disparity, focus in the
    middle of the disparity range, so radii of a pixel or two), and the lens is optimised too; its
    gradients must be finite and non-zero. Returns {"before": loss, "after": loss} (evaluation-mode
    losses, which are deterministic).
    """
    torch.manual_seed(0)
    backbone = factory(scene_info)
    backbone.train()
    rays = make_camera_rays(scene_info, image_index=1)
    target = target_colours(rays)
    extra = _extra_batch(backbone, scene_info, extra_batch)
    params = [{"params": list(ps), "lr": lr} for ps in backbone.param_groups().values() if list(ps)]
    dof_args = None
    lens = None
    if dof:
        focus = 0.5 / max(scene_info.ndc_near, 1e-6) if scene_info.ndc else 0.5 * (1 / scene_info.near + 1 / scene_info.far)
        lens = LensParams(scene_info.num_images, init_K=2.0, init_focus_disparity=focus)
        head = ScatterHead(gamma=2.0, units="physical", in_focus_radius_px=0.0, ndc_near=scene_info.ndc_near)
        dof_args = (head, lens, PATCH, PATCH, 1)
        params.append({"params": lens.param_groups()["lens"], "lr": lr})
    optimizer = torch.optim.Adam(params)

    def eval_loss() -> float:
        backbone.eval()
        with torch.no_grad():
            parts = _training_step_losses(backbone, rays, target, extra, 0, dof_args)
        backbone.train()
        return float(sum(v for k, v in parts.items() if not k.startswith("extra/")))

    before = eval_loss()
    for step in range(steps):
        backbone.on_train_step(step)
        parts = _training_step_losses(backbone, rays, target, extra, step, dof_args)
        loss = sum(parts.values())
        if not torch.isfinite(loss):
            _fail("training_step", f"loss is {float(loss)} at step {step} (parts: { {k: float(v) for k, v in parts.items()} })")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        for name, p in backbone.named_parameters():
            if p.grad is not None and not torch.isfinite(p.grad).all():
                _fail("training_step", f"gradient of {name} is not finite at step {step}")
        if lens is not None and step == 0:
            grads = [p.grad for p in lens.param_groups()["lens"]]
            if any(g is None or not torch.isfinite(g).all() for g in grads) or all(float(g.abs().sum()) == 0 for g in grads):
                _fail("training_step", "with DoF, the lens parameters got no finite, non-zero gradient")
        optimizer.step()
    after = eval_loss()
    if not after < before:
        _fail("training_step", f"{steps} Adam steps on a fixed batch did not lower the loss (dof={dof}): {before} -> {after}")
    return {"before": before, "after": after}


def check_backbone(
    factory: Factory,
    *,
    scene_info: Optional[SceneInfo] = None,
    dof: bool = True,
    extra_batch: Optional[Mapping[str, Any]] = None,
) -> dict[str, Any]:
    """Run every check; return a small report (param-group sizes, smoke losses). Raises AssertionError."""
    scene_info = scene_info or DEFAULT_SCENE
    check_forward(factory, scene_info)
    check_gradients(factory, scene_info)
    groups = check_param_groups(factory, scene_info)
    check_eval_determinism(factory, scene_info)
    check_inference_render(factory, scene_info, extra_batch=extra_batch)
    report: dict[str, Any] = {"param_groups": groups}
    report["train"] = check_training_step(factory, scene_info, dof=False, extra_batch=extra_batch)
    if dof:
        report["train_dof"] = check_training_step(factory, scene_info, dof=True, extra_batch=extra_batch)
    return report


class BackboneContract:
    """pytest mix-in: subclass it as ``class TestX(BackboneContract)`` and define ``make_backbone``.

    Attributes to override: ``make_backbone(scene_info) -> Backbone`` (static or class method),
    ``scene_info`` (default :data:`DEFAULT_SCENE`), ``dof`` (run the DoF training step, default True),
    ``extra_batch`` (values for required batch keys without a synthetic default).
    """

    scene_info: SceneInfo = DEFAULT_SCENE
    dof: bool = True
    extra_batch: Optional[Mapping[str, Any]] = None

    @staticmethod
    def make_backbone(scene_info: SceneInfo) -> Backbone:  # pragma: no cover - overridden
        raise NotImplementedError("define make_backbone(scene_info) in your test class")

    def _factory(self) -> Factory:
        return type(self).make_backbone

    def test_contract_forward(self):
        check_forward(self._factory(), self.scene_info)

    def test_contract_gradients(self):
        check_gradients(self._factory(), self.scene_info)

    def test_contract_param_groups(self):
        check_param_groups(self._factory(), self.scene_info)

    def test_contract_eval_determinism_and_chunking(self):
        check_eval_determinism(self._factory(), self.scene_info)

    def test_contract_inference_render(self):
        check_inference_render(self._factory(), self.scene_info, extra_batch=self.extra_batch)

    def test_contract_training_step(self):
        check_training_step(self._factory(), self.scene_info, dof=False, extra_batch=self.extra_batch)

    def test_contract_training_step_dof(self):
        if not self.dof:
            import pytest

            pytest.skip("dof = False for this backbone")
        check_training_step(self._factory(), self.scene_info, dof=True, extra_batch=self.extra_batch)
