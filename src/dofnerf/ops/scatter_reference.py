"""Slow, obviously-correct float64 reference of DoF-NeRF Algorithm 1 (source-major scatter).

The literal double loop: for every source pixel i (python loop) with r_i = |S_i|, for every target j in
the square window of half-width floor(r_i) + 1 that lies inside the image, add
w_ij = (0.5 + 0.5 tanh(4 (r_i k_ij - l_ij))) / (r_i^2 + 0.2) to W_j and w_ij C_i^gamma to I_j; then
B = (I / W)^(1/gamma). The inner window is evaluated with numpy (still one source at a time, scattering
into the W and I buffers). k_ij is Eq. 9 written out again here with ``math`` (independently of
:func:`dofnerf.ops.optics.polygon_aperture_factor`). The only deliberate departures from the paper are
the two guards that :mod:`dofnerf.ops.scatter` documents (``ROOT_MIN_RADIANCE``), applied the same way.
Use on small inputs only (tests): it costs a python iteration per source pixel.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from .scatter import RADIUS_SQ_OFFSET, ROOT_MIN_RADIANCE, SOFT_EDGE_SLOPE, _check_inputs


def _polygon_factor_np(dx: np.ndarray, dy: np.ndarray, blades: int, rotation: float) -> np.ndarray:
    """Eq. 9: sin(pi/2 - pi/n) / sin(pi/2 - pi/n + mod(|atan2(dy, dx) + phi|, 2 pi / n))."""
    half_inner = math.pi / 2.0 - math.pi / blades
    psi = np.mod(np.abs(np.arctan2(dy, dx) + rotation), 2.0 * math.pi / blades)
    return math.sin(half_inner) / np.sin(half_inner + psi)


def scatter_defocus_reference(
    radiance: Tensor,
    defocus: Tensor,
    *,
    gamma: float,
    blades: int | None = None,
    rotation: float = 0.0,
) -> Tensor:
    """Algorithm 1 in float64, source by source. Same signature and checks as ``scatter_defocus``.

    Returns a float64 (B, H, W, C) tensor on the CPU.

    Example (the fast op agrees with it)::

        >>> from dofnerf.ops.scatter import scatter_defocus
        >>> radiance = torch.zeros(1, 5, 5, 3, dtype=torch.float64)
        >>> radiance[0, 2, 2] = 1.0
        >>> defocus = torch.full((1, 5, 5), 1.5, dtype=torch.float64)
        >>> reference = scatter_defocus_reference(radiance, defocus, gamma=1.0)
        >>> bool(torch.allclose(scatter_defocus(radiance, defocus, gamma=1.0), reference, atol=1e-12))
        True
    """
    _check_inputs(radiance, defocus, gamma, blades, rotation)
    gamma = float(gamma)
    C_in = radiance.detach().cpu().to(torch.float64).numpy()
    S = defocus.detach().cpu().to(torch.float64).numpy()
    B, H, W, C = C_in.shape
    if gamma == 1:
        lin = C_in
    elif gamma < 1:
        lin = np.maximum(C_in, ROOT_MIN_RADIANCE) ** gamma
    else:
        lin = C_in**gamma
    Wbuf = np.zeros((B, H, W), dtype=np.float64)
    Ibuf = np.zeros((B, H, W, C), dtype=np.float64)
    for b in range(B):
        for yi in range(H):
            for xi in range(W):
                r = abs(float(S[b, yi, xi]))
                half = math.floor(r) + 1
                y0, y1 = max(0, yi - half), min(H - 1, yi + half)
                x0, x1 = max(0, xi - half), min(W - 1, xi + half)
                dy = np.arange(y0, y1 + 1, dtype=np.float64)[:, None] - yi
                dx = np.arange(x0, x1 + 1, dtype=np.float64)[None, :] - xi
                dy, dx = np.broadcast_arrays(dy, dx)
                l = np.sqrt(dx * dx + dy * dy)
                k = 1.0 if blades is None else _polygon_factor_np(dx, dy, int(blades), float(rotation))
                w = (0.5 + 0.5 * np.tanh(SOFT_EDGE_SLOPE * (r * k - l))) / (r * r + RADIUS_SQ_OFFSET)
                Wbuf[b, y0 : y1 + 1, x0 : x1 + 1] += w
                Ibuf[b, y0 : y1 + 1, x0 : x1 + 1, :] += w[:, :, None] * lin[b, yi, xi][None, None, :]
    x = Ibuf / Wbuf[..., None]
    if gamma != 1:
        x = np.maximum(x, max(ROOT_MIN_RADIANCE**gamma, np.finfo(np.float64).tiny)) ** (1.0 / gamma)
    return torch.from_numpy(x)
