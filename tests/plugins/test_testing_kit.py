"""dofnerf.testing: the contract kit passes a correct backbone and catches each kind of broken one."""

import pytest
import torch
from torch import nn

from dofnerf.api import RenderOutput
from dofnerf.backbones.nerf.model import NeRFBackbone
from dofnerf.testing import (
    DEFAULT_SCENE,
    BackboneContract,
    check_backbone,
    check_eval_determinism,
    check_inference_render,
    check_forward,
    check_gradients,
    check_param_groups,
    check_training_step,
    synthetic_batch_entry,
)

TINY = dict(depth=2, width=16, skip=-1, xyz_freqs=3, dir_freqs=2, n_coarse=8, n_fine=8)


def nerf(cls=NeRFBackbone):
    return lambda scene_info: cls(scene_info=scene_info, **TINY)


class TestNeRFPassesTheContract(BackboneContract):
    """The built-in NeRF through the pytest mix-in (the same tests a plugin gets)."""

    make_backbone = staticmethod(nerf())


def test_metric_scene_too():
    from dofnerf.api import SceneInfo

    metric = SceneInfo(ndc=False, near=1.0, far=5.0, ndc_near=1.0, scene_bbox=((-3, -3, -6), (3, 3, 0)), num_images=4)
    report = check_backbone(nerf(), scene_info=metric)
    assert report["train"]["after"] < report["train"]["before"]


class LeavesOneOut(NeRFBackbone):
    def param_groups(self):
        params = list(self.parameters())
        return {"field": params[1:]}


class CountsTwice(NeRFBackbone):
    def param_groups(self):
        params = list(self.parameters())
        return {"field": params, "extra": params[:1]}


class NoisyEval(NeRFBackbone):
    def forward(self, rays, *, training=False):
        out = super().forward(rays, training=training)
        out.rgb = (out.rgb + 1e-3 * torch.rand_like(out.rgb)).clamp(0, 1)
        return out


class BatchDependent(NeRFBackbone):
    def forward(self, rays, *, training=False):
        out = super().forward(rays, training=training)
        out.rgb = (out.rgb * 0.5 + 0.5 * out.rgb.mean(0, keepdim=True)).clamp(0, 1)
        return out


class WrongShape(NeRFBackbone):
    def forward(self, rays, *, training=False):
        out = super().forward(rays, training=training)
        return RenderOutput(rgb=out.rgb[:, :2], disparity=out.disparity, acc=out.acc)


class NanGradient(NeRFBackbone):
    def forward(self, rays, *, training=False):
        out = super().forward(rays, training=training)
        out.rgb = out.rgb + 0.0 * torch.sqrt(out.rgb - out.rgb)  # sqrt'(0) = inf -> 0 * inf = NaN
        return out


class DoesNotLearn(NeRFBackbone):
    def forward(self, rays, *, training=False):
        out = super().forward(rays, training=training)
        out.rgb = out.rgb * 0.0 + 0.5 + 0.0 * out.rgb.detach()
        out.extras = {k: v for k, v in out.extras.items() if not k.endswith("_rgb")}
        return out


class CachesInEval(NeRFBackbone):
    """Keeps a tensor made in its first forward pass (a lazily built colour scale) and multiplies every
    later render by it: made under inference mode, it cannot be saved for a training step's backward."""

    def forward(self, rays, *, training=False):
        out = super().forward(rays, training=training)
        if not hasattr(self, "_scale"):
            self._scale = torch.full((1, 3), 0.5)
        out.rgb = out.rgb * self._scale
        return out


class InferenceOutputs(NeRFBackbone):
    """Returns the inference-mode render itself (an inference tensor) from render_rays_inference."""

    def render_rays_inference(self, rays, chunk=4096):
        with torch.inference_mode():
            return self.render_rays_chunked(rays, chunk=chunk)


class NeedsUnknownKey(NeRFBackbone):
    required_batch_keys = ("lidar",)


@pytest.mark.parametrize(
    "cls, check, match",
    [
        (LeavesOneOut, check_param_groups, r"\[param_groups\] trainable parameters in no group"),
        (CountsTwice, check_param_groups, r"\[param_groups\] parameter .* is in groups 'field' and 'extra'"),
        (NoisyEval, check_eval_determinism, r"\[eval_determinism\] rgb differs"),
        (BatchDependent, check_eval_determinism, r"\[chunked_render\] rgb"),
        (WrongShape, check_forward, r"rgb has shape \(48, 2\); expected \(48, 3\)"),
        (NanGradient, check_gradients, r"\[gradients\] gradient of .* NaN"),
        (DoesNotLearn, check_training_step, r"\[training_step\] .* did not lower the loss"),
        (CachesInEval, check_inference_render, r"\[inference_render\] a training step after render_rays_inference failed"),
        (InferenceOutputs, check_inference_render, r"\[inference_render\] render_rays_inference returned rgb as an inference tensor"),
        (NeedsUnknownKey, check_training_step, r"required batch key 'lidar'"),
    ],
)
def test_kit_catches_broken_backbones(cls, check, match):
    with pytest.raises(AssertionError, match=match):
        check(nerf(cls), DEFAULT_SCENE)


def test_not_a_backbone():
    with pytest.raises(AssertionError, match="expected a dofnerf.api.Backbone subclass"):
        check_forward(lambda si: nn.Linear(2, 2))


def test_synthetic_sparse_depth_matches_the_sampler_format():
    entry = synthetic_batch_entry("sparse_depth", DEFAULT_SCENE, n=10)
    assert set(entry) == {"rays", "depth", "t", "weight", "image_index", "pixel"}
    assert entry["t"].shape == (10,) and ((entry["t"] > 0) & (entry["t"] < 1)).all()
    # NDC: disparity (1 - t) / n = 1 / depth
    assert torch.allclose((1 - entry["t"]) / DEFAULT_SCENE.ndc_near, 1 / entry["depth"])
