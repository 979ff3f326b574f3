"""Thin-lens optics: circle of confusion, aperture parameter K, defocus radius, polygonal apertures.

Pure functions on tensors (python numbers are accepted wherever a tensor is, taken as float64 0-d
tensors, and broadcast as usual: a 0-d tensor keeps the dtype of a dimensioned tensor it meets).
Units:

- lengths (``focal_length``, ``aperture_diameter``, ``depth``, ``focus_distance``) share one unit
  (scene units or metres; the CoC diameter comes out in that unit, on the sensor);
- ``focal_px`` is the focal length in pixels, so ``K`` is in *pixels per unit disparity*;
- disparity is metric inverse depth 1/z (1 / the length unit);
- the defocus radius ``S`` is signed, in pixels: ``S = K * (disparity - focus_disparity)``; its
  magnitude is the CoC *radius* r of Algorithm 1 (half the diameter of Eq. 8 expressed in pixels).

References: DoF-NeRF supplement, Eq. 7 (exact CoC), Eq. 8 (far-focus approximation), Eq. 9
(polygonal aperture factor).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "coc_diameter_exact",
    "coc_diameter_approx",
    "aperture_K_from_lens",
    "aperture_diameter_from_K",
    "f_number_from_aperture_diameter",
    "aperture_diameter_from_f_number",
    "defocus_radius",
    "polygon_aperture_factor",
]


def _t(x: Tensor | float) -> Tensor:
    """Tensors pass through; python numbers become float64 0-d tensors (no float32 rounding)."""
    return x if isinstance(x, Tensor) else torch.tensor(float(x), dtype=torch.float64)


def coc_diameter_exact(
    depth: Tensor | float,
    focus_distance: Tensor | float,
    focal_length: Tensor | float,
    aperture_diameter: Tensor | float,
) -> Tensor:
    """Exact thin-lens CoC diameter (Eq. 7): ``delta = f D |F - h| / (h (F - f))``.

    Args:
        depth: object distance h (any shape, > 0), same unit as the others.
        focus_distance: focus distance F (> focal_length, broadcastable against ``depth``).
        focal_length: focal length f.
        aperture_diameter: aperture diameter D.

    Returns:
        The CoC diameter on the sensor, same unit, broadcast shape. Zero at ``depth == focus_distance``.
        No clamps: ``depth`` must be positive and ``focus_distance != focal_length`` (a lens focused at
        its own focal length images at infinity; the formula has a pole there).

    Example (35 mm at f/4 focused at 2 m; objects at 1, 2 and 4 m)::

        >>> h = torch.tensor([1.0, 2.0, 4.0], dtype=torch.float64)
        >>> coc_diameter_exact(h, 2.0, 0.035, 0.035 / 4)
        tensor([1.5585e-04, 0.0000e+00, 7.7926e-05], dtype=torch.float64)
    """
    h, F = _t(depth), _t(focus_distance)
    return _t(focal_length) * aperture_diameter * (F - h).abs() / (h * (F - focal_length))


def coc_diameter_approx(
    depth: Tensor | float,
    focus_distance: Tensor | float,
    focal_length: Tensor | float,
    aperture_diameter: Tensor | float,
) -> Tensor:
    """Far-focus CoC diameter (Eq. 8): ``delta = f D |1/F - 1/h|`` (valid for F, h >> f).

    Linear in disparity 1/h, which is why the defocus radius is ``K (d - d_F)``. Same arguments and
    units as :func:`coc_diameter_exact`; the ratio exact/approx is ``F / (F - f)``.

    Example (the lens of :func:`coc_diameter_exact`'s example)::

        >>> h = torch.tensor([1.0, 2.0, 4.0], dtype=torch.float64)
        >>> coc_diameter_approx(h, 2.0, 0.035, 0.035 / 4)
        tensor([1.5313e-04, 0.0000e+00, 7.6563e-05], dtype=torch.float64)
    """
    h, F = _t(depth), _t(focus_distance)
    return _t(focal_length) * aperture_diameter * (1.0 / F - 1.0 / h).abs()


def aperture_K_from_lens(focal_px: Tensor | float, aperture_diameter: Tensor | float) -> Tensor:
    """Aperture parameter K (pixels per unit disparity) of a thin lens: ``K = f_px * D / 2``.

    Eq. 8 in pixels gives the CoC *diameter* ``f_px D |d - d_F|``; K is the slope of the *radius*,
    hence the factor 1/2. ``aperture_diameter`` is in the scene's length unit (disparity is 1/that unit).

    Example: a 400 px focal length and a 0.02 aperture give 4 px of radius per unit disparity::

        >>> aperture_K_from_lens(400.0, 0.02)
        tensor(4., dtype=torch.float64)
    """
    return _t(focal_px) * aperture_diameter / 2.0


def aperture_diameter_from_K(K: Tensor | float, focal_px: Tensor | float) -> Tensor:
    """Inverse of :func:`aperture_K_from_lens`: ``D = 2 K / f_px`` (scene length units).

    Example::

        >>> aperture_diameter_from_K(4.0, 400.0)
        tensor(0.0200, dtype=torch.float64)
    """
    return 2.0 * _t(K) / focal_px


def f_number_from_aperture_diameter(
    focal_length: Tensor | float, aperture_diameter: Tensor | float
) -> Tensor:
    """f-number ``N = f / D`` (focal length and aperture diameter in the same unit).

    Example::

        >>> f_number_from_aperture_diameter(0.05, 0.0125)
        tensor(4., dtype=torch.float64)
    """
    return _t(focal_length) / aperture_diameter


def aperture_diameter_from_f_number(focal_length: Tensor | float, f_number: Tensor | float) -> Tensor:
    """Aperture diameter ``D = f / N`` (same unit as ``focal_length``).

    Example::

        >>> aperture_diameter_from_f_number(0.05, 4.0)
        tensor(0.0125, dtype=torch.float64)
    """
    return _t(focal_length) / f_number


def _per_batch(value: Tensor | float, like: Tensor, name: str) -> Tensor:
    """Make a scalar or (B,) value broadcast over ``like`` of shape (B, ...)."""
    if not isinstance(value, Tensor):
        return torch.tensor(float(value), dtype=like.dtype, device=like.device)
    t = value.to(device=like.device)
    if not t.is_floating_point():
        t = t.to(like.dtype)
    if t.ndim == 0:
        return t
    if t.ndim == 1:
        if like.ndim == 0 or t.shape[0] != like.shape[0]:
            raise ValueError(
                f"{name} has shape {tuple(t.shape)}; expected a scalar or (B,) with B = "
                f"disparity.shape[0] = {like.shape[0] if like.ndim else 'none (0-d disparity)'}"
            )
        return t.reshape((t.shape[0],) + (1,) * (like.ndim - 1))
    raise ValueError(f"{name} has shape {tuple(t.shape)}; expected a scalar or a (B,) tensor")


def defocus_radius(
    disparity: Tensor, K: Tensor | float, focus_disparity: Tensor | float
) -> Tensor:
    """Signed defocus radius in pixels, ``S = K * (disparity - focus_disparity)`` (Algorithm 1, line 1).

    Broadcasting: ``disparity`` is (B, ...) (typically (B, H, W) or (B, P, P)); ``K`` and
    ``focus_disparity`` are each a python float, a 0-d tensor, or a (B,) tensor holding one value per
    batch element (image), which is aligned with the *leading* dimension of ``disparity`` (reshaped to
    (B, 1, ..., 1)), never with the trailing one. Anything else raises ValueError naming the argument.

    Args:
        disparity: metric inverse depth 1/z.
        K: pixels per unit disparity (see :func:`aperture_K_from_lens`).
        focus_disparity: disparity of the in-focus plane, 1/F.

    Returns:
        (B, ...) signed radius; |S| is the CoC radius r in pixels. Differentiable in all three inputs.

    Example: one image (B = 1) with K = 8 focused at disparity 0.5; nearer than focus is positive::

        >>> defocus_radius(torch.tensor([[0.25, 0.5, 0.875]]), torch.tensor([8.0]), torch.tensor([0.5]))
        tensor([[-2.,  0.,  3.]])
    """
    if not isinstance(disparity, Tensor):
        raise ValueError(f"disparity must be a tensor, got {type(disparity).__name__}")
    k = _per_batch(K, disparity, "K")
    f = _per_batch(focus_disparity, disparity, "focus_disparity")
    return k * (disparity - f)


def polygon_aperture_factor(
    dx: Tensor | float, dy: Tensor | float, blades: int, rotation: float | Tensor = 0.0
) -> Tensor:
    """Polygonal aperture factor k_ij of Eq. 9 for offsets (dx, dy) from source to target pixel.

    ``k = sin(pi/2 - pi/n) / sin(pi/2 - pi/n + mod(|theta + phi|, 2 pi / n))`` with
    ``theta = atan2(dy, dx)`` (the supplement writes arctan(dy/dx); atan2 keeps the full angle, which
    odd blade counts need: with arctan an odd polygon would be folded onto its point reflection).

    Geometry: writing ``psi = mod(|theta + phi|, 2 pi/n)``, ``k = cos(pi/n) / cos(psi - pi/n)``, the
    polar equation of a regular n-gon of circumradius 1 (k = 1 at the vertices, ``cos(pi/n)`` at edge
    midpoints). So ``l < r k`` is exactly "the offset lies inside the n-gon of circumradius r", whose
    vertices sit at angles ``theta = -phi + 2 pi j / n``. The absolute value is harmless: the
    n-gon's radius function is even and 2 pi/n periodic. ``dx`` is the column offset, ``dy`` the row
    offset (rows grow downwards in the image), both target minus source. At (0, 0), atan2 = 0 and k = 1.

    Args:
        dx, dy: offsets in pixels (broadcastable tensors, or python numbers which are taken as float64;
            integer tensors are promoted to float64).
        blades: number of aperture blades n >= 3.
        rotation: phi in radians.

    Returns:
        k in [cos(pi/n), 1], broadcast shape of dx and dy.

    Example: a hexagon, towards a vertex (1), an edge midpoint (cos 30 degrees) and the opposite vertex::

        >>> polygon_aperture_factor(torch.tensor([1.0, 0.0, -1.0]), torch.tensor([0.0, 1.0, 0.0]), 6)
        tensor([1.0000, 0.8660, 1.0000])
    """
    if isinstance(blades, bool) or not isinstance(blades, int) or blades < 3:
        raise ValueError(f"blades must be an integer >= 3, got {blades!r}")
    dx_t = dx if isinstance(dx, Tensor) else torch.tensor(float(dx), dtype=torch.float64)
    dy_t = dy if isinstance(dy, Tensor) else torch.tensor(float(dy), dtype=torch.float64)
    dtype = torch.promote_types(dx_t.dtype, dy_t.dtype)
    if not dtype.is_floating_point:
        dtype = torch.float64
    dx_t, dy_t = dx_t.to(dtype), dy_t.to(dtype)
    half_inner = math.pi / 2.0 - math.pi / blades
    sector = 2.0 * math.pi / blades
    theta = torch.atan2(dy_t, dx_t)
    psi = torch.remainder((theta + rotation).abs(), sector)
    return math.sin(half_inner) / torch.sin(half_inner + psi)
