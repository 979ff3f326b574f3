"""Volume rendering along rays: density activation, interval lengths, alpha, weights, compositing.

All functions are pure (tensors in, tensors out), work in any floating dtype and on any device, and
keep every output finite on the numerical hard cases (docs/reliability.md): rays
in empty space (acc = 0), opaque samples (alpha = 1), exp overflow of the density, 1/depth near 0.

Shapes: N rays, S samples per ray, C channels. The sample at ``t[:, i]`` stands for the interval
``[t[:, i], t[:, i + 1])``; the last one reaches the far bound of its ray.

Each fast function has a slow, obviously-correct reference beside it (``*_reference``) that the
tests compare against in float64.
"""

from __future__ import annotations

from typing import Callable, Mapping

import torch
import torch.nn.functional as F
from torch import Tensor

#: Largest input of the truncated exponential density activation. ``exp(15) ~ 3.3e6`` is far beyond
#: the density at which one sample is opaque (sigma * delta > 14 gives alpha > 1 - 1e-6), and it keeps
#: float32 and bfloat16 (overflow above exp(88.7)) well clear of inf. (float16 overflows above exp(11.1):
#: compute densities in float32.) It guards: exp overflow to inf -> inf * 0 = NaN in alpha and grads.
TRUNC_EXP_MAX_INPUT = 15.0

#: Smallest interval length. Sample positions come from sorting and from inverse-CDF sampling, whose
#: float rounding can put ``t[i + 1]`` a hair below ``t[i]`` (or the last sample past ``t_far``); a
#: negative interval would give alpha < 0 and weights outside [0, 1]. Guards: negative deltas.
MIN_DELTA = 0.0

#: Transmittance is computed in log space from ``log1p(-alpha)``; alpha is clamped to at most
#: ``1 - ALPHA_MAX_GAP`` there. It guards: ``log1p(-1) = -inf`` and its infinite gradient
#: ``-1 / (1 - alpha)`` (NaN in backward) when one sample is fully opaque. The clamp changes the
#: transmittance behind an opaque sample from 0 to at most 1e-6 per opaque sample. 1e-6 is
#: representable next to 1 in float32 (its epsilon is 1.19e-7).
ALPHA_MAX_GAP = 1e-6

#: Smallest NDC disparity. ``expected_t`` can land a rounding error past the far plane t = 1, which
#: would make ``(1 - t) / ndc_near`` slightly negative: no physical inverse depth is negative.
NDC_MIN_DISPARITY = 0.0

#: Smallest metric depth (working units) before taking its reciprocal in :func:`metric_disparity`.
#: It guards 1/z at z = 0 (inf) and the 1/z^2 gradient near it. Working units are rescaled so that
#: the scene's near bound is of order 1, so no real surface is this close.
METRIC_MIN_DEPTH = 1e-4


class _TruncExp(torch.autograd.Function):
    """exp(min(x, TRUNC_EXP_MAX_INPUT)) whose gradient is the same clamped exp.

    Above the clamp the true gradient is 0; we pass ``exp(TRUNC_EXP_MAX_INPUT)`` instead (as
    instant-ngp's truncated exp does) so that a sample pushed past the clamp can still come back,
    and the gradient stays bounded by ``exp(TRUNC_EXP_MAX_INPUT) * |grad_output|``.
    """

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:  # type: ignore[override]
        out = torch.exp(x.clamp(max=TRUNC_EXP_MAX_INPUT))
        ctx.save_for_backward(out)
        return out

    @staticmethod
    def backward(ctx, grad_output: Tensor) -> Tensor:  # type: ignore[override]
        (out,) = ctx.saved_tensors
        return grad_output * out


def trunc_exp(x: Tensor) -> Tensor:
    """Truncated exponential (see :data:`TRUNC_EXP_MAX_INPUT`): (...) -> (...), never inf.

    Example (e^100 is capped at e^15, about 3.3e6)::

        >>> trunc_exp(torch.tensor([0.0, 1.0, 100.0]))
        tensor([1.0000e+00, 2.7183e+00, 3.2690e+06])
    """
    return _TruncExp.apply(x)


#: Density activations by config name: raw MLP output (N, S) -> density sigma >= 0 (N, S).
#: ``relu`` is the NeRF paper's; ``softplus`` is smooth (no dead samples); ``trunc_exp`` is
#: instant-ngp's, for grid fields whose raw outputs are log-densities.
DENSITY_ACTIVATIONS: Mapping[str, Callable[[Tensor], Tensor]] = {
    "relu": F.relu,
    "softplus": F.softplus,
    "trunc_exp": trunc_exp,
}


def activate_density(raw: Tensor, kind: str = "relu") -> Tensor:
    """Raw density (N, S) -> non-negative density sigma (N, S), by ``kind`` in DENSITY_ACTIVATIONS.

    Example::

        >>> activate_density(torch.tensor([[-1.0, 2.0]]), "relu")
        tensor([[0., 2.]])
    """
    try:
        fn = DENSITY_ACTIVATIONS[kind]
    except KeyError:
        raise ValueError(
            f"unknown density activation {kind!r}; expected one of {sorted(DENSITY_ACTIVATIONS)}"
        ) from None
    return fn(raw)


def _check_rays_samples(name: str, x: Tensor) -> None:
    if x.dim() != 2:
        raise ValueError(f"{name} must have shape (N, S), got {tuple(x.shape)}")


def sample_deltas(t: Tensor, t_far: Tensor, directions_norm: Tensor | None = None) -> Tensor:
    """Interval length of each sample: (N, S) sample positions -> (N, S) lengths.

    ``delta_i = t_{i+1} - t_i`` and, for the last sample, ``t_far - t_{S-1}`` (the ray's far bound,
    (N,)). Multiplied by ``directions_norm`` (N,) when given, so that densities are per unit of world
    (or NDC) length for non-unit directions. Clamped to at least :data:`MIN_DELTA`.

    The released NeRF code uses 1e10 for the last interval. We do not: in NDC the far plane t = 1 is
    already at infinite depth, so the last interval is finite there, and a huge last interval makes
    the last sample opaque whenever its density is not exactly zero. That turns every ray's residual
    transmittance into colour and depth of the last sample; here it stays with the far bound (see
    :func:`expected_t`), and ``acc`` keeps meaning "how much the ray hit".

    Example (one ray, samples at 0, 0.25, 0.5, far bound 1)::

        >>> sample_deltas(torch.tensor([[0.0, 0.25, 0.5]]), torch.tensor([1.0]))
        tensor([[0.2500, 0.2500, 0.5000]])
    """
    _check_rays_samples("t", t)
    if t_far.shape != t.shape[:1]:
        raise ValueError(f"t_far must have shape ({t.shape[0]},), got {tuple(t_far.shape)}")
    deltas = torch.cat([t[:, 1:] - t[:, :-1], t_far[:, None] - t[:, -1:]], dim=-1)
    deltas = deltas.clamp(min=MIN_DELTA)
    if directions_norm is not None:
        if directions_norm.shape != t.shape[:1]:
            raise ValueError(
                f"directions_norm must have shape ({t.shape[0]},), got {tuple(directions_norm.shape)}"
            )
        deltas = deltas * directions_norm[:, None]
    return deltas


def alpha_from_density(density: Tensor, deltas: Tensor) -> Tensor:
    """Opacity of each interval: alpha = 1 - exp(-sigma * delta), (N, S), (N, S) -> (N, S).

    Computed as ``-expm1(-sigma delta)``, accurate for small sigma * delta (where ``1 - exp`` loses
    all digits in float32). Inputs are non-negative, so alpha is in [0, 1].

    Example: empty, sigma delta = 1 (1 - 1/e), and opaque::

        >>> alpha_from_density(torch.tensor([[0.0, 2.0, 1e9]]), torch.tensor([[0.5, 0.5, 0.5]]))
        tensor([[0.0000, 0.6321, 1.0000]])
    """
    if density.shape != deltas.shape:
        raise ValueError(
            f"density {tuple(density.shape)} and deltas {tuple(deltas.shape)} must have the same shape"
        )
    return -torch.expm1(-density * deltas)


def weights_from_alpha(alpha: Tensor) -> tuple[Tensor, Tensor]:
    """Compositing weights and transmittance: alpha (N, S) -> (weights (N, S), transmittance (N, S)).

    ``T_i = prod_{j<i} (1 - alpha_j)`` (exclusive: T_0 = 1) and ``w_i = alpha_i T_i``. T is computed
    in log space as ``exp(exclusive_cumsum(log1p(-alpha)))`` with alpha clamped to at most
    ``1 - ALPHA_MAX_GAP`` (finite log and gradient for opaque samples). The clamped alpha is also
    used in the weights so that ``sum_i w_i = 1 - T_S`` exactly (telescoping): acc never exceeds 1
    beyond rounding. The gradient of alpha above the clamp is lost; there d alpha / d sigma is
    already below 1e-6 * delta.

    Example::

        >>> weights, transmittance = weights_from_alpha(torch.tensor([[0.5, 0.5, 1.0]]))
        >>> weights, transmittance
        (tensor([[0.5000, 0.2500, 0.2500]]), tensor([[1.0000, 0.5000, 0.2500]]))
    """
    _check_rays_samples("alpha", alpha)
    alpha = alpha.clamp(max=1.0 - ALPHA_MAX_GAP)
    log_survive = torch.log1p(-alpha)
    log_t = torch.cumsum(log_survive, dim=-1)
    log_t = torch.cat([torch.zeros_like(log_t[:, :1]), log_t[:, :-1]], dim=-1)
    transmittance = torch.exp(log_t)
    return alpha * transmittance, transmittance


def weights_from_alpha_reference(alpha: Tensor) -> tuple[Tensor, Tensor]:
    """Slow reference of :func:`weights_from_alpha`: the literal product, one sample at a time."""
    n, s = alpha.shape
    running = torch.ones(n, dtype=alpha.dtype, device=alpha.device)
    cols = []
    for i in range(s):
        cols.append(running.clone())
        running = running * (1.0 - alpha[:, i])
    trans = torch.stack(cols, dim=-1)
    return alpha * trans, trans


def distortion_loss(weights: Tensor, s_edges: Tensor) -> Tensor:
    """Distortion loss of mip-NeRF 360 (Barron et al. 2022, Eq. 15) per ray: (N, S), (N, S + 1) -> (N,).

    ``sum_ij w_i w_j |m_i - m_j| + 1/3 sum_i w_i^2 (s_{i+1} - s_i)`` with ``m_i`` the interval
    midpoints. It is small when a ray's weight sits in few short intervals close together, so it
    penalises the semi-transparent clouds a field grows to explain views that disagree. ``s_edges``
    must be sorted along each ray; pass them normalised to [0, 1] per ray (``(t - near) / (far - near)``)
    so that the loss does not scale with the scene's units. The double sum is computed in O(S) from
    exclusive prefix sums: ``2 sum_i w_i (m_i W_<i - (wm)_<i)``.

    Example: half the weight on each of two adjacent intervals of width 0.5
    (``2 * 0.25 * 0.5 + (0.25 * 0.5 + 0.25 * 0.5) / 3 = 1/3``)::

        >>> distortion_loss(torch.tensor([[0.5, 0.5]]), torch.tensor([[0.0, 0.5, 1.0]]))
        tensor([0.3333])
    """
    _check_rays_samples("weights", weights)
    if s_edges.shape != (weights.shape[0], weights.shape[1] + 1):
        raise ValueError(f"s_edges {tuple(s_edges.shape)} must be (N, S + 1) for weights {tuple(weights.shape)}")
    mid = 0.5 * (s_edges[:, 1:] + s_edges[:, :-1])
    width = s_edges[:, 1:] - s_edges[:, :-1]
    wm = weights * mid
    w_before = torch.cumsum(weights, dim=-1) - weights
    wm_before = torch.cumsum(wm, dim=-1) - wm
    between = 2.0 * (weights * (mid * w_before - wm_before)).sum(dim=-1)
    within = (weights.square() * width).sum(dim=-1) / 3.0
    return between + within


def distortion_loss_reference(weights: Tensor, s_edges: Tensor) -> Tensor:
    """Slow reference of :func:`distortion_loss`: the literal double sum over every pair of intervals."""
    mid = 0.5 * (s_edges[:, 1:] + s_edges[:, :-1])
    pairwise = (mid[:, :, None] - mid[:, None, :]).abs()
    between = torch.einsum("ni,nj,nij->n", weights, weights, pairwise)
    within = (weights.square() * (s_edges[:, 1:] - s_edges[:, :-1])).sum(dim=-1) / 3.0
    return between + within


def composite(values: Tensor, weights: Tensor) -> Tensor:
    """Weighted sum along each ray: values (N, S, C), weights (N, S) -> (N, C).

    ``sum_i w_i v_i``, not divided by the accumulation (as the paper and NeRF): a ray through empty
    space renders black (0), and a white background, if wanted, is ``+ (1 - acc)`` by the caller.

    Example::

        >>> composite(torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]), torch.tensor([[0.25, 0.5]]))
        tensor([[0.2500, 0.5000, 0.0000]])
    """
    if values.dim() != 3 or values.shape[:2] != weights.shape:
        raise ValueError(
            f"values must be (N, S, C) matching weights (N, S); got {tuple(values.shape)} "
            f"and {tuple(weights.shape)}"
        )
    return torch.einsum("ns,nsc->nc", weights, values)


def accumulation(weights: Tensor) -> Tensor:
    """Accumulated opacity ``sum_i w_i``: (N, S) -> (N,), in [0, 1] up to rounding.

    Example::

        >>> accumulation(torch.tensor([[0.25, 0.5]]))
        tensor([0.7500])
    """
    _check_rays_samples("weights", weights)
    return weights.sum(dim=-1)


def expected_t(weights: Tensor, t_mid: Tensor, t_far: Tensor) -> Tensor:
    """Expected ray parameter of the termination point: (N, S), (N, S), (N,) -> (N,).

    ``sum_i w_i t_i + (1 - acc) t_far``: the residual transmittance (the part of the ray that hit
    nothing) terminates on the far bound. No division, so it is finite at acc = 0 (there it equals
    ``t_far``: in NDC, infinitely far, disparity 0). It equals the paper's ``sum(w t) / sum(w)``
    wherever acc = 1 and differs from it only where acc < 1, where the paper's version is undefined
    (acc = 0) or pulled towards the few samples that were hit. ``t_mid`` is the representative t of
    each sample (the sample position for NeRF's point samples).

    Example: weight 0.75 at t = 0.2 and 0.6; the remaining 0.25 ends on the far bound 1
    (``0.05 + 0.3 + 0.25``)::

        >>> expected_t(torch.tensor([[0.25, 0.5]]), torch.tensor([[0.2, 0.6]]), torch.tensor([1.0]))
        tensor([0.6000])
    """
    if weights.shape != t_mid.shape:
        raise ValueError(
            f"weights {tuple(weights.shape)} and t_mid {tuple(t_mid.shape)} must have the same shape"
        )
    if t_far.shape != weights.shape[:1]:
        raise ValueError(f"t_far must have shape ({weights.shape[0]},), got {tuple(t_far.shape)}")
    acc = weights.sum(dim=-1)
    return (weights * t_mid).sum(dim=-1) + (1.0 - acc) * t_far


def ndc_disparity(t_ndc: Tensor, ndc_near: float) -> Tensor:
    """Metric inverse depth from the NDC ray parameter: (N,) -> (N,), ``(1 - t) / ndc_near``.

    In NeRF's NDC warp, ``1 - t_ndc = ndc_near / |z|``, so 1/|z| is linear in t and needs no
    reciprocal. Clamped to at least :data:`NDC_MIN_DISPARITY` (t past the far plane by rounding).

    Example (the near plane, halfway, the far plane at infinity)::

        >>> ndc_disparity(torch.tensor([0.0, 0.5, 1.0]), 1.0)
        tensor([1.0000, 0.5000, 0.0000])
    """
    if not ndc_near > 0:
        raise ValueError(f"ndc_near must be positive, got {ndc_near}")
    return ((1.0 - t_ndc) / ndc_near).clamp(min=NDC_MIN_DISPARITY)


def metric_disparity(depth_z: Tensor, min_depth: float = METRIC_MIN_DEPTH) -> Tensor:
    """Inverse depth ``1 / max(z, min_depth)`` of a metric z-depth (N,) -> (N,) (see METRIC_MIN_DEPTH).

    Example::

        >>> metric_disparity(torch.tensor([2.0, 4.0]))
        tensor([0.5000, 0.2500])
    """
    if not min_depth > 0:
        raise ValueError(f"min_depth must be positive, got {min_depth}")
    return 1.0 / depth_z.clamp(min=min_depth)


def ray_disparity(t_hit: Tensor, *, ndc: bool, ndc_near: float = 1.0) -> Tensor:
    """Inverse depth (N,) of the expected termination ``t_hit`` (N,) of a ray batch.

    NDC rays: ``(1 - t) / ndc_near`` (exact). Metric rays: the z-depth is t itself, because
    ``dofnerf.data.rays`` builds directions whose camera-space z component is -1 (NeRF's get_rays
    convention: ``d = R (x, y, -1)``), so ``o + t d`` lies t in front of the camera along its viewing
    axis, for any camera orientation. (A data source with unit directions would need ``t * (d . axis)``;
    the camera axis is not part of :class:`dofnerf.api.Rays`.)

    Example::

        >>> ray_disparity(torch.tensor([0.5]), ndc=True)
        tensor([0.5000])
    """
    if ndc:
        return ndc_disparity(t_hit, ndc_near)
    return metric_disparity(t_hit)
