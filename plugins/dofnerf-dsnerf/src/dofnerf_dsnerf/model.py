"""DS-NeRF (Deng et al., "Depth-supervised NeRF: Fewer Views and Faster Training for Free", CVPR 2022)
as dofnerf backbones: the NeRF backbone (``backbone=dsnerf``, :class:`DSNeRFBackbone`) or the grid
backbone (``backbone=dsgrid``, :class:`DSGridBackbone`) plus a depth loss on sparse points
(:class:`DepthSupervision`), one of two (``depth_loss``):

- ``mse`` (the default: what the released code's LLFF configs train with, ``depth_loss = True``,
  ``weighted_loss``): the squared error between the ray's expected termination ``sum_k w_k t_k`` and
  the point's ``D_j``, weighted by the point weight c_j::

      L_depth = lambda_D * mean_j [ c_j (sum_k w_jk t_jk - D_j)^2 ]

- ``kl``: the paper's ray-termination loss (Eq. 8-9), below. In the released code it is a separate
  option (``sigma_loss``) with its own weight (``sigma_lambda``); here it takes ``depth_lambda`` too.

The KL loss (DS-NeRF Eq. 8-9, written here in its cross-entropy form). For a sparse point j seen by a
training view, the ray r_j through its projection should terminate at the point's ray parameter
``D_j`` (``batch["sparse_depth"]["t"]``: NDC t for NDC scenes, the metric ray parameter otherwise).
DS-NeRF models the target termination distribution as a Gaussian ``N(D_j, sigma_j^2)`` and minimises
the KL divergence from it to the ray's termination distribution ``h`` (the volume-rendering weights
``w_k`` at samples ``t_k``)::

    L_depth = lambda_D * mean_j [ c_j * sum_k -g_jk log(w_jk + eps) ]
    g_jk    = exp(-(t_jk - D_j)^2 / (2 sigma_j^2)) dt_jk / sum_k' exp(-(t_jk' - D_j)^2 / (2 sigma_j^2)) dt_jk'

``sum_k -g_jk log w_jk`` is the cross-entropy H(g, w) = KL(g || w) + H(g); H(g) does not depend on
the field, so its gradient is the gradient of the KL divergence. ``dt`` are the sample intervals (the
quadrature of DS-NeRF's integral over t). Difference from the paper's discrete sum: there the
Gaussian is not normalised over the samples, which scales each ray's loss by ~ sigma_j sqrt(2 pi) and
makes it vanish when no sample lies within a few sigma of D_j (a coarse ray with 8 samples); the
normalised g always puts its mass on the samples nearest D_j.

Constants (DS-NeRF's published settings):

- ``lambda_D = 0.1``: ``depth_lambda`` in every LLFF config of the released code, the weight of its
  MSE depth loss (not of the KL loss, whose weight there is ``sigma_lambda``).
- per-point weight ``c_j = 2 exp(-(e_j / mean e)^2)`` from the reprojection error e_j (pixels): the
  released code's ``load_colmap_depth``; dofnerf's data layer computes it
  (``dofnerf.data.samplers.ds_nerf_weights``) and hands it over as ``batch["sparse_depth"]["weight"]``.
- ``sigma_j``: the paper takes the uncertainty from the reprojection error. The error is in pixels and
  the ray parameter is not, so here ``sigma_j = sigma * max(e_j / mean e, sigma_min_relative)``:
  ``sigma`` (config, ray-parameter units) is the width at the mean error. ``e_j / mean e`` is
  recovered exactly from the weight, ``sqrt(-log(c_j / 2))``. Ground-truth points
  (``data.sparse_points=groundtruth``) all have the same error, so their width is exactly ``sigma``.
- DS-NeRF supervises the rendered ray of the network it trains; NeRF's coarse network decides where
  the fine samples go, so the loss is applied to the fine and (``coarse_lambda``, default the same
  lambda) the coarse weights, as the separate terms ``depth`` and ``depth_coarse``.
"""

from __future__ import annotations

from typing import Any, ClassVar, Mapping, Optional

import torch
from torch import Tensor

from dofnerf.api import RenderOutput
from dofnerf.backbones.grid.model import GridBackbone
from dofnerf.backbones.nerf.model import NeRFBackbone
from dofnerf.errors import ConfigError
from dofnerf.ops.volume import sample_deltas
from dofnerf_dsnerf.config import DSNERF_DEFAULTS

DEPTH_LAMBDA = DSNERF_DEFAULTS.depth_lambda
"""DS-NeRF's ``depth_lambda`` (LLFF configs of the released code): the weight of the MSE depth loss."""

DEPTH_LOSSES = ("mse", "kl")
"""The depth losses ``DSNeRFBackbone(depth_loss=...)`` accepts (see the module docstring)."""

LOG_WEIGHT_EPS = 1e-10
"""Added to the rendering weights before the log: guards log(0) for samples the ray never reaches
(their target mass g is then ~0 too, so the term stays finite and its gradient bounded by g / eps)."""

MIN_POINT_WEIGHT = 1e-30
"""Floor on the DS-NeRF point weight c_j before recovering the relative error sqrt(-log(c_j / 2)):
guards log(0) for a weight that underflowed (a point with error > ~8x the mean; its loss term is
multiplied by c_j ~ 0 anyway)."""

SIGMA_MIN_RELATIVE = 0.1
"""Smallest sigma_j / sigma: a point with (near) zero reprojection error still gets a Gaussian of
width 0.1 sigma, not a zero-width one (guards the division by sigma_j^2)."""


def relative_error_from_weight(point_weight: Tensor) -> Tensor:
    """e / mean(e) from DS-NeRF's weight c = 2 exp(-(e / mean e)^2): (M,) -> (M,), >= 0."""
    ratio = (point_weight.clamp_min(MIN_POINT_WEIGHT) / 2.0).clamp_max(1.0)
    return torch.sqrt(-torch.log(ratio))


def point_sigma(point_weight: Tensor, sigma: float) -> Tensor:
    """sigma_j = sigma * max(e_j / mean e, SIGMA_MIN_RELATIVE): (M,) -> (M,) ray-parameter units."""
    return sigma * relative_error_from_weight(point_weight).clamp_min(SIGMA_MIN_RELATIVE)


def target_distribution(t: Tensor, t_far: Tensor, target_t: Tensor, sigma: Tensor) -> Tensor:
    """The normalised discretised Gaussian g over samples (see the module docstring).

    Args:
        t: (M, S) sorted sample positions; t_far: (M,) far bound; target_t: (M,) D_j; sigma: (M,) > 0.
    Returns:
        (M, S), each row sums to 1.
    """
    dt = sample_deltas(t, t_far)
    logits = -((t - target_t[:, None]) ** 2) / (2.0 * sigma[:, None] ** 2) + torch.log(dt)
    return torch.softmax(logits, dim=-1)


def ray_termination_loss(
    weights: Tensor, t: Tensor, t_far: Tensor, target_t: Tensor, point_weight: Tensor, sigma: Tensor
) -> Tensor:
    """DS-NeRF's depth loss (unweighted by lambda): mean_j c_j * H(g_j, w_j).

    Args:
        weights: (M, S) rendering weights; t: (M, S) their sample positions; t_far: (M,);
        target_t: (M,) D_j; point_weight: (M,) c_j; sigma: (M,) sigma_j.
    Returns:
        scalar >= 0 (weights <= 1), differentiable w.r.t. ``weights``.
    """
    g = target_distribution(t.detach(), t_far, target_t, sigma)
    cross_entropy = -(g * torch.log(weights + LOG_WEIGHT_EPS)).sum(dim=-1)
    return (point_weight * cross_entropy).mean()


def ray_termination_loss_reference(weights, t, t_far, target_t, point_weight, sigma) -> Tensor:
    """Slow float64 per-ray, per-sample loop of :func:`ray_termination_loss` (for tests)."""
    import math

    total = torch.zeros((), dtype=torch.float64)
    m, s = weights.shape
    for j in range(m):
        gauss = []
        for k in range(s):
            dt = (float(t[j, k + 1]) if k + 1 < s else float(t_far[j])) - float(t[j, k])
            dt = max(dt, 1e-10)
            gauss.append(math.exp(-((float(t[j, k]) - float(target_t[j])) ** 2) / (2 * float(sigma[j]) ** 2)) * dt)
        norm = sum(gauss)
        ce = torch.zeros((), dtype=torch.float64)
        for k in range(s):
            ce = ce - (gauss[k] / norm) * torch.log(weights[j, k].to(torch.float64) + LOG_WEIGHT_EPS)
        total = total + float(point_weight[j]) * ce
    return total / m


def expected_termination(weights: Tensor, t: Tensor) -> Tensor:
    """The ray's expected termination ``sum_k w_k t_k`` (ray-parameter units): (M, S), (M, S) -> (M,)."""
    return (weights * t).sum(dim=-1)


def depth_mse_loss(weights: Tensor, t: Tensor, target_t: Tensor, point_weight: Tensor) -> Tensor:
    """The released code's weighted MSE depth loss (unweighted by lambda): mean_j c_j (t_hat_j - D_j)^2.

    Args:
        weights: (M, S) rendering weights; t: (M, S) their sample positions; target_t: (M,) D_j;
        point_weight: (M,) c_j.
    Returns:
        scalar >= 0, differentiable w.r.t. ``weights``.
    """
    return (point_weight * (expected_termination(weights, t) - target_t) ** 2).mean()


def depth_mse_loss_reference(weights, t, target_t, point_weight) -> Tensor:
    """Slow float64 per-ray loop of :func:`depth_mse_loss` (for tests)."""
    total = torch.zeros((), dtype=torch.float64)
    m, s = weights.shape
    for j in range(m):
        t_hat = sum(weights[j, k].to(torch.float64) * float(t[j, k]) for k in range(s))
        total = total + float(point_weight[j]) * (t_hat - float(target_t[j])) ** 2
    return total / m


class DepthSupervision:
    """DS-NeRF's depth loss on the sparse-depth rays that the data layer provides as
    ``batch["sparse_depth"]``, added to a backbone's own loss terms. A mixin that comes before the
    backbone class in the bases (``class DSNeRFBackbone(DepthSupervision, NeRFBackbone)``): its
    ``__init__`` takes the depth loss's arguments and hands every other one to the backbone's.

    The loss reads ``extras["weights"]`` / ``extras["t_samples"]`` of the rendered sparse rays (and
    ``coarse_weights`` / ``coarse_t`` where the backbone has a coarse network), which both built-in
    backbones return; ``extra_losses`` keeps every term of the backbone's own (the grid's
    regularisers, for one).

    Args:
        depth_loss: ``mse`` (the released code's LLFF setting) or ``kl`` (the paper's Eq. 8-9).
        depth_lambda: lambda_D (DS-NeRF: 0.1, the weight of its MSE depth loss).
        coarse_lambda: weight of the same loss on the coarse network's weights (None: depth_lambda;
            0: fine only; no effect on a backbone without a coarse network).
        sigma: Gaussian width at the mean reprojection error, in ray-parameter units (NDC t for NDC
            scenes, where t in [0, 1] covers the whole depth range).
        max_depth_rays: use at most this many of the sparse rays per step (None: all the data layer
            gives; DS-NeRF uses as many depth rays as colour rays).
        **backbone_kwargs: the backbone's arguments (scene_info included).
    Raises:
        ConfigError naming the key for a bad value.
    """

    required_batch_keys: ClassVar[tuple[str, ...]] = ("sparse_depth",)

    def __init__(
        self,
        *args: Any,
        depth_loss: str = DSNERF_DEFAULTS.depth_loss,
        depth_lambda: float = DEPTH_LAMBDA,
        coarse_lambda: Optional[float] = DSNERF_DEFAULTS.coarse_lambda,
        sigma: float = DSNERF_DEFAULTS.sigma,
        max_depth_rays: Optional[int] = DSNERF_DEFAULTS.max_depth_rays,
        **backbone_kwargs: Any,
    ):
        super().__init__(*args, **backbone_kwargs)  # type: ignore[call-arg]
        if depth_loss not in DEPTH_LOSSES:
            raise ConfigError(f"backbone.depth_loss={depth_loss!r}: expected one of {', '.join(DEPTH_LOSSES)}")
        for key, value in (("depth_lambda", depth_lambda), ("coarse_lambda", coarse_lambda)):
            if value is not None and (not isinstance(value, (int, float)) or isinstance(value, bool) or value < 0):
                raise ConfigError(f"backbone.{key}={value!r}: expected a non-negative number")
        if not isinstance(sigma, (int, float)) or isinstance(sigma, bool) or not sigma > 0:
            raise ConfigError(f"backbone.sigma={sigma!r}: expected a positive number (ray-parameter units)")
        if max_depth_rays is not None and (isinstance(max_depth_rays, bool) or not isinstance(max_depth_rays, int) or max_depth_rays < 1):
            raise ConfigError(f"backbone.max_depth_rays={max_depth_rays!r}: expected a positive integer or null")
        self.depth_loss = depth_loss
        self.depth_lambda = float(depth_lambda)
        self.coarse_lambda = self.depth_lambda if coarse_lambda is None else float(coarse_lambda)
        self.sigma = float(sigma)
        self.max_depth_rays = max_depth_rays

    def depth_losses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """``{"depth": ..., "depth_coarse": ...}`` (weighted) of the batch's sparse-depth rays, rendered
        here; ``depth_coarse`` only where the backbone has coarse weights and ``coarse_lambda > 0``."""
        sparse = batch.get("sparse_depth")
        if sparse is None:
            raise ConfigError(
                f"{type(self).__name__} needs batch['sparse_depth']: set data.sparse_points=colmap or groundtruth"
            )
        rays = sparse["rays"]
        target_t, point_weight = sparse["t"], sparse["weight"]
        if self.max_depth_rays is not None and len(rays) > self.max_depth_rays:
            keep = slice(0, self.max_depth_rays)  # the sampler's draw is already uniformly random
            rays, target_t, point_weight = rays[keep], target_t[keep], point_weight[keep]
        device = rays.origins.device
        target_t = target_t.to(device=device, dtype=rays.origins.dtype)
        point_weight = point_weight.to(device=device, dtype=rays.origins.dtype)
        sigma = point_sigma(point_weight, self.sigma)
        rendered = self(rays, training=self.training)
        ex = rendered.extras

        def loss(weights: Tensor, t: Tensor) -> Tensor:
            if self.depth_loss == "mse":
                return depth_mse_loss(weights, t, target_t, point_weight)
            return ray_termination_loss(weights, t, rays.far, target_t, point_weight, sigma)

        losses = {"depth": self.depth_lambda * loss(ex["weights"], ex["t_samples"])}
        if self.coarse_lambda > 0 and "coarse_weights" in ex:
            losses["depth_coarse"] = self.coarse_lambda * loss(ex["coarse_weights"], ex["coarse_t"])
        return losses

    def extra_losses(self, output: RenderOutput, batch: Mapping[str, Any], *, step: int) -> dict[str, Tensor]:
        losses = dict(super().extra_losses(output, batch, step=step))  # type: ignore[misc]
        losses.update(self.depth_losses(batch))
        return losses


class DSNeRFBackbone(DepthSupervision, NeRFBackbone):
    """NeRF (every :class:`~dofnerf.backbones.nerf.model.NeRFBackbone` argument) plus DS-NeRF's depth
    loss (:class:`DepthSupervision`, whose arguments it adds)."""


class DSGridBackbone(DepthSupervision, GridBackbone):
    """The grid backbone (every :class:`~dofnerf.backbones.grid.model.GridBackbone` argument) plus
    DS-NeRF's depth loss (:class:`DepthSupervision`, whose arguments it adds). The grid has no coarse
    network, so the loss is on its main samples only (``coarse_lambda`` has no effect). Depth
    supervision at the grid's cost: the built-in Table 4 (``conf/sweep/bench/tab4.yaml``) runs it beside
    the grid's Tables 2, 3, 5 and 6.
    """
