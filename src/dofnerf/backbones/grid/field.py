"""A factorised tri-plane field (K-Planes style) with a coarse-to-fine resolution schedule.

Geometry: three 2-D feature planes over the scene box, ``xy``, ``xz`` and ``yz``. A point's feature at
one scale is the Hadamard product of the three bilinear lookups (``grid_sample``, ``align_corners=True``)
and the scales are concatenated (K-Planes, Fridovich-Keil et al. 2023).

Coarse-to-fine without re-creating parameters: every plane parameter is allocated once at its *final*
resolution ``R_f = (base - 1) * 2**L + 1``. At level ``l`` the field reads only the nodes at stride
``2**(L_eff - l)`` (a strided view, i.e. a ``(base - 1) * 2**l + 1`` grid), so the coarse stage has
few degrees of freedom. Raising the level overwrites the full parameter with the bilinear upsampling of
the current coarse plane. Because bilinear interpolation with ``align_corners=True`` on a grid whose nodes
contain the coarse nodes reproduces a piecewise-bilinear function exactly, the represented function is
unchanged by the switch (up to float rounding; tested). Parameter tensors keep their shape and identity,
so a standard optimiser created once keeps working (its moments for nodes that were unused stay zero).
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: the three planes as pairs of coordinate axes (x=0, y=1, z=2); plane k is sampled at (u, v) =
#: (point[a], point[b]) with u along the plane's width (last) axis and v along its height axis.
PLANE_AXES: tuple[tuple[int, int], ...] = ((0, 1), (0, 2), (1, 2))


def is_dyadic_resolution(resolution: int, base: int) -> bool:
    """Whether ``resolution == (base - 1) * 2**k + 1`` for some k >= 0 (needed for exact upsampling)."""
    if base < 2 or resolution < base:
        return False
    ratio = (resolution - 1) / (base - 1)
    k = round(math.log2(ratio)) if ratio > 0 else -1
    return k >= 0 and (base - 1) * 2**k + 1 == resolution


def normalise_points(points: Tensor, bbox: Tensor) -> Tensor:
    """Map points in the box to [-1, 1]^3.

    Args:
        points: (P, 3) points in ray space.
        bbox: (2, 3) box corners [min, max].
    Returns:
        (P, 3) normalised coordinates (outside the box they exceed [-1, 1]; grid_sample clamps).
    """
    lo, hi = bbox[0], bbox[1]
    return (points - lo) * (2.0 / (hi - lo)) - 1.0


#: ``coords[:, PLANE_COLUMNS].view(P, 3, 2)`` holds each plane's (u, v) pair (one gather for all planes).
PLANE_COLUMNS: tuple[int, ...] = tuple(axis for pair in PLANE_AXES for axis in pair)


def plane_grid(coords: Tensor) -> Tensor:
    """The ``grid_sample`` sampling grid of the three planes.

    Args:
        coords: (P, 3) normalised coordinates.
    Returns:
        (3, 1, P, 2): plane k gets (u, v) = (coords[:, a], coords[:, b]) for (a, b) = PLANE_AXES[k].
    """
    if coords.dim() != 2 or coords.shape[1] != 3:
        raise ValueError(f"coords must be (P, 3), got {tuple(coords.shape)}")
    return coords[:, list(PLANE_COLUMNS)].view(-1, 3, 2).transpose(0, 1).unsqueeze(1)


#: ``grid_sample`` / ``grid_sampler_2d_backward`` enum values of the lookup: bilinear, border padding.
_BILINEAR, _BORDER = 0, 1


def _grid_sample_planes(planes: Tensor, grid: Tensor) -> Tensor:
    """(3, C, R, R) planes at a (3, 1, P, 2) grid -> (3, C, 1, P) (bilinear, border, corners aligned)."""
    return F.grid_sample(planes, grid, mode="bilinear", padding_mode="border", align_corners=True)


class _TriPlaneLookup(torch.autograd.Function):
    """The Hadamard product of the three plane lookups with a hand-written backward.

    Autograd's version of ``xy * xz * yz`` over ``grid_sample(...)[:, :, 0].unbind(0)`` records eight
    nodes whose backward allocates and fills four (3, C, P)-sized buffers (two products' gradients, the
    stack of the unbind, the select's zero-filled gradient) before ``grid_sample``'s backward runs. Here
    the three factor gradients are written straight into the one buffer that
    ``grid_sampler_2d_backward`` reads, which asks only for the planes' gradient (the sampling grid
    holds sample positions, never trained). About 7% less time for a two-scale lookup with its backward
    on 2 CPU threads (2.80 -> 2.59 ms for 7000 points and 8 channels, docs/backbones.md). Gradients are tested against autograd through
    :func:`triplane_features_reference` and by ``gradcheck``.
    """

    @staticmethod
    def forward(ctx, planes: Tensor, grid: Tensor) -> Tensor:
        sampled = _grid_sample_planes(planes, grid)  # (3, C, 1, P)
        xy, xz, yz = sampled[:, :, 0, :].unbind(0)  # (C, P) views
        xy_xz = xy * xz
        ctx.save_for_backward(planes, grid, sampled, xy_xz)
        return (xy_xz * yz).t()  # (P, C)

    @staticmethod
    def backward(ctx, grad_features: Tensor):
        planes, grid, sampled, xy_xz = ctx.saved_tensors
        if not ctx.needs_input_grad[0]:
            return None, None
        grad = grad_features.t()  # (C, P)
        xy, xz, yz = sampled[:, :, 0, :].unbind(0)
        grad_sampled = torch.empty_like(sampled)
        g_xy, g_xz, g_yz = grad_sampled[:, :, 0, :].unbind(0)
        grad_yz = grad * yz
        torch.mul(grad_yz, xz, out=g_xy)
        torch.mul(grad_yz, xy, out=g_xz)
        torch.mul(grad, xy_xz, out=g_yz)
        grad_planes, _ = torch.ops.aten.grid_sampler_2d_backward(
            grad_sampled, planes, grid, _BILINEAR, _BORDER, True, [True, False]
        )
        return grad_planes, None


def triplane_features_on_grid(planes: Tensor, grid: Tensor) -> Tensor:
    """Hadamard product of the three bilinear plane lookups at a precomputed :func:`plane_grid`.

    Args:
        planes: (3, C, R, R) feature planes xy, xz, yz (height axis = second coordinate of the pair).
        grid: (3, 1, P, 2) from :func:`plane_grid` (shared by every scale of a field).
    Returns:
        (P, C) features (a transposed view). Differentiable in ``planes`` only (:class:`_TriPlaneLookup`).
    """
    if planes.dim() != 4 or planes.shape[0] != 3:
        raise ValueError(f"planes must be (3, C, R, R), got {tuple(planes.shape)}")
    grid = grid.detach().to(planes.dtype)
    if not torch.is_grad_enabled() or not planes.requires_grad:
        sampled = _grid_sample_planes(planes, grid)
        xy, xz, yz = sampled[:, :, 0, :].unbind(0)
        return (xy * xz * yz).t()
    return _TriPlaneLookup.apply(planes, grid)


def triplane_features(planes: Tensor, coords: Tensor) -> Tensor:
    """Hadamard product of the three bilinear plane lookups.

    Args:
        planes: (3, C, R, R) feature planes xy, xz, yz (height axis = second coordinate of the pair).
        coords: (P, 3) normalised coordinates in [-1, 1] (clamped to the border outside).
    Returns:
        (P, C) features.
    """
    return triplane_features_on_grid(planes, plane_grid(coords))


def triplane_features_reference(planes: Tensor, coords: Tensor) -> Tensor:
    """Slow, explicit reference of :func:`triplane_features` (float64 loops over corners).

    Args:
        planes: (3, C, R, R).
        coords: (P, 3) in [-1, 1].
    Returns:
        (P, C) features.
    """
    planes = planes.double()
    coords = coords.double().clamp(-1.0, 1.0)
    _, channels, height, width = planes.shape
    out = torch.ones(coords.shape[0], channels, dtype=torch.float64)
    for k, (a, b) in enumerate(PLANE_AXES):
        u = (coords[:, a] + 1.0) * 0.5 * (width - 1)  # continuous column index
        v = (coords[:, b] + 1.0) * 0.5 * (height - 1)  # continuous row index
        u0 = u.floor().clamp(0, width - 1).long()
        v0 = v.floor().clamp(0, height - 1).long()
        u1 = (u0 + 1).clamp(max=width - 1)
        v1 = (v0 + 1).clamp(max=height - 1)
        fu = (u - u0.double()).unsqueeze(1)
        fv = (v - v0.double()).unsqueeze(1)
        plane = planes[k]  # (C, H, W)
        value = (
            plane[:, v0, u0].T * (1 - fu) * (1 - fv)
            + plane[:, v0, u1].T * fu * (1 - fv)
            + plane[:, v1, u0].T * (1 - fu) * fv
            + plane[:, v1, u1].T * fu * fv
        )
        out = out * value
    return out


def upsample_plane(plane: Tensor, resolution: int) -> Tensor:
    """Bilinear upsampling of (..., R, R) planes to (..., resolution, resolution), corners aligned.

    For ``resolution - 1`` a multiple of ``R - 1`` the upsampled grid represents the same
    piecewise-bilinear function as the input.
    """
    lead = plane.shape[:-2]
    flat = plane.reshape(-1, 1, *plane.shape[-2:])
    up = F.interpolate(flat, size=(resolution, resolution), mode="bilinear", align_corners=True)
    return up.reshape(*lead, resolution, resolution)


def plane_total_variation_reference(planes: Tensor) -> Tensor:
    """Mean squared difference of neighbouring nodes along both plane axes (autograd reference of
    :func:`plane_total_variation`).

    Args:
        planes: (..., R_v, R_u) with R_v, R_u >= 2.
    Returns:
        () scalar.
    """
    dv = planes[..., 1:, :] - planes[..., :-1, :]
    du = planes[..., :, 1:] - planes[..., :, :-1]
    return dv.square().mean() + du.square().mean()


def _tv_axis_gradient(diffs: Tensor, dim: int) -> Tensor:
    """Gradient of ``sum(d^2)`` for ``d = diff(p, dim)`` with respect to p, over 2: ``d[i-1] - d[i]``
    (``d[-1] = d[n] = 0``), i.e. minus the difference of d padded with a zero at both ends.

    Args:
        diffs: (..., R_v - 1, R_u) for dim -2, (..., R_v, R_u - 1) for dim -1.
    Returns:
        (..., R_v, R_u).
    """
    pad = (0, 0, 1, 1) if dim == -2 else (1, 1)
    return -torch.diff(F.pad(diffs, pad), dim=dim)


class _PlaneTotalVariation(torch.autograd.Function):
    """Sum over several planes of :func:`plane_total_variation_reference`, with the gradient in closed
    form: for ``d = p[i+1] - p[i]`` along an axis with ``n`` differences,
    ``d mean(d^2) / d p[i] = 2 (d[i-1] - d[i]) / n`` (:func:`_tv_axis_gradient`). Per plane two
    ``diff`` calls and two dot products forward, two pads and two ``diff`` calls backward, against
    autograd's slice, subtraction, square and mean nodes and their backward's zero-filled slices (the TV
    runs on every plane at every step)."""

    @staticmethod
    def forward(ctx, *planes: Tensor) -> Tensor:
        total = planes[0].new_zeros(())
        saved = []
        for p in planes:
            dv = torch.diff(p, dim=-2)
            du = torch.diff(p, dim=-1)
            saved += [dv, du]
            total = total + torch.dot(dv.reshape(-1), dv.reshape(-1)) / dv.numel()
            total = total + torch.dot(du.reshape(-1), du.reshape(-1)) / du.numel()
        ctx.save_for_backward(*saved)
        return total

    @staticmethod
    def backward(ctx, grad_value: Tensor):
        saved = ctx.saved_tensors
        grads = []
        for k, needs in enumerate(ctx.needs_input_grad):
            dv, du = saved[2 * k], saved[2 * k + 1]
            if not needs:
                grads.append(None)
                continue
            grad_v = _tv_axis_gradient(dv, -2).mul_(2.0 * grad_value / dv.numel())
            grads.append(grad_v.add_(_tv_axis_gradient(du, -1).mul_(2.0 * grad_value / du.numel())))
        return tuple(grads)


def plane_total_variation(*planes: Tensor) -> Tensor:
    """Mean squared difference of neighbouring nodes along both plane axes, summed over ``planes``
    (closed-form gradient).

    Args:
        planes: one or more (..., R_v, R_u) tensors with R_v, R_u >= 2 (strided views are fine; the
            shapes may differ).
    Returns:
        () scalar, equal to the sum of :func:`plane_total_variation_reference` over ``planes`` (tested,
        values and gradients).
    """
    if not planes:
        raise ValueError("plane_total_variation needs at least one plane")
    return _PlaneTotalVariation.apply(*planes)


class TriPlaneField(nn.Module):
    """Multi-scale tri-plane features with a coarse-to-fine level.

    Args:
        resolutions: final resolution of each scale, each ``(base_resolution - 1) * 2**k + 1``.
        base_resolution: resolution at level 0 (a scale never exceeds its final resolution).
        num_features: channels per scale (output is ``num_features * len(resolutions)``).
        bbox: (2, 3) scene box.
        init_range: features are initialised uniform in this range (product of three planes).
    """

    def __init__(
        self,
        resolutions: Sequence[int],
        base_resolution: int,
        num_features: int,
        bbox: Tensor,
        init_range: tuple[float, float] = (0.1, 0.5),
    ) -> None:
        super().__init__()
        if not resolutions:
            raise ValueError("resolutions must not be empty")
        for res in resolutions:
            if not is_dyadic_resolution(int(res), int(base_resolution)):
                raise ValueError(
                    f"resolution {res} is not (base_resolution - 1) * 2**k + 1 with base_resolution="
                    f"{base_resolution}"
                )
        self.resolutions = [int(r) for r in resolutions]
        self.base_resolution = int(base_resolution)
        self.num_features = int(num_features)
        self.max_level = max(self._levels_of(r) for r in self.resolutions)
        lo, hi = init_range
        self.planes = nn.ParameterList(
            [
                nn.Parameter(torch.empty(3, num_features, r, r).uniform_(lo, hi))
                for r in self.resolutions
            ]
        )
        self.register_buffer("bbox", torch.as_tensor(bbox, dtype=torch.float32).clone())
        # current coarse-to-fine level (a buffer so that checkpoints carry it)
        self.register_buffer("level", torch.zeros((), dtype=torch.int64))

    @property
    def output_dim(self) -> int:
        return self.num_features * len(self.resolutions)

    def _levels_of(self, resolution: int) -> int:
        return int(round(math.log2((resolution - 1) / (self.base_resolution - 1))))

    def current_resolution(self, scale: int) -> int:
        """Resolution that scale ``scale`` reads at the current level."""
        level = min(int(self.level), self._levels_of(self.resolutions[scale]))
        return (self.base_resolution - 1) * 2**level + 1

    def effective_planes(self) -> list[Tensor]:
        """The (3, C, r, r) planes the field reads now (strided views of the full parameters)."""
        out = []
        for s, param in enumerate(self.planes):
            stride = (self.resolutions[s] - 1) // (self.current_resolution(s) - 1)
            out.append(param if stride == 1 else param[:, :, ::stride, ::stride])
        return out

    def forward(self, points: Tensor) -> Tensor:
        """Features of (P, 3) ray-space points: (P, output_dim)."""
        grid = plane_grid(normalise_points(points, self.bbox.to(points.dtype)))
        feats = [triplane_features_on_grid(p.contiguous(), grid) for p in self.effective_planes()]
        return feats[0] if len(feats) == 1 else torch.cat(feats, dim=-1)

    @torch.no_grad()
    def set_level(self, level: int) -> bool:
        """Raise (or keep) the coarse-to-fine level; returns whether anything changed.

        Raising overwrites each full-resolution parameter in place with the bilinear upsampling of the
        plane read at the current level, so the represented function is preserved.
        """
        level = max(0, min(int(level), self.max_level))
        if level == int(self.level):
            return False
        if level < int(self.level):
            raise ValueError(f"coarse-to-fine level can only grow ({int(self.level)} -> {level})")
        current = [p.detach().clone() for p in self.effective_planes()]
        for s, param in enumerate(self.planes):
            if current[s].shape[-1] != param.shape[-1]:
                param.copy_(upsample_plane(current[s], param.shape[-1]))
        self.level.fill_(level)
        return True
