"""A minimal backbone: one MLP (positional encoding -> density, rgb) on stratified samples, plus a learned
background colour for the light that passes through the scene. Not view dependent, no hierarchical
sampling: the smallest real thing that meets the dofnerf.api.Backbone contract."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from dofnerf.api import Backbone, Rays, RenderOutput, SceneInfo
from dofnerf.errors import ConfigError
from dofnerf.ops.encoding import encoding_dim, positional_encoding
from dofnerf.ops.sampling import stratified_t
from dofnerf.ops.volume import (
    accumulation, activate_density, alpha_from_density, composite, expected_t, metric_disparity,
    ndc_disparity, sample_deltas, weights_from_alpha,
)


class TinyFieldBackbone(Backbone):
    """Args: scene_info (added by the framework), width / depth of the MLP, xyz_freqs (positional
    encoding frequencies), n_samples per ray."""

    def __init__(self, scene_info: SceneInfo, width: int = 64, depth: int = 3, xyz_freqs: int = 6, n_samples: int = 48):
        super().__init__()
        for key, value in (("width", width), ("depth", depth), ("n_samples", n_samples)):
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"backbone.{key}={value!r}: expected a positive integer")
        self.scene_info, self.xyz_freqs, self.n_samples = scene_info, int(xyz_freqs), int(n_samples)
        layers, in_dim = [], encoding_dim(3, self.xyz_freqs, True)
        for _ in range(depth):
            layers += [nn.Linear(in_dim, width), nn.ReLU()]
            in_dim = width
        self.mlp = nn.Sequential(*layers, nn.Linear(in_dim, 4))  # raw density, rgb logits
        self.background = nn.Parameter(torch.zeros(3))  # sigmoid -> the background colour

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        # two groups, so that +train.group_lr.background=... can give the background its own rate
        return {"field": list(self.mlp.parameters()), "background": [self.background]}

    def forward(self, rays: Rays, *, training: bool = False) -> RenderOutput:
        t = stratified_t(rays.near, rays.far, self.n_samples, perturb=training)  # (N, S)
        points = rays.origins[:, None, :] + t[..., None] * rays.directions[:, None, :]
        raw = self.mlp(positional_encoding(points, self.xyz_freqs))
        density = activate_density(raw[..., 0], "softplus")
        deltas = sample_deltas(t, rays.far, torch.linalg.vector_norm(rays.directions, dim=-1))
        weights, _ = weights_from_alpha(alpha_from_density(density, deltas))
        acc = accumulation(weights)
        rgb = composite(torch.sigmoid(raw[..., 1:]), weights) + (1.0 - acc)[:, None] * torch.sigmoid(self.background)
        t_hit = expected_t(weights, t, rays.far)
        disparity = ndc_disparity(t_hit, rays.ndc_near) if rays.ndc else metric_disparity(t_hit * rays.directions[:, 2].abs())
        return RenderOutput(rgb=rgb, disparity=disparity, acc=acc, extras={"weights": weights, "t_samples": t},
                            stats={"field_evals_per_ray": float(self.n_samples)})
