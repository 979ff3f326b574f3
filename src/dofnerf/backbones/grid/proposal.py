"""A tiny density-only proposal grid and the interlevel (histogram) loss that trains it.

mip-NeRF 360 (Barron et al. 2022) replaces NeRF's coarse network by a proposal network that only
predicts density; its weights along the ray must *bound from above* the main field's weights, which
the interlevel loss enforces. Here the proposal is a one-scale tri-plane with a few channels and a
tiny head, so it costs a fraction of the main field per sample.

Step functions: a ray's samples are intervals with edges ``t`` (N, S + 1) and per-interval weights
``w`` (N, S).
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor, nn

from dofnerf.backbones.grid.field import TriPlaneField
from dofnerf.ops.volume import activate_density

#: Added to the main weight in the denominator of the interlevel loss. It guards the division by a
#: main-field weight of 0 (an interval of empty space); the numerator is then 0 as well.
INTERLEVEL_EPS = 1e-7


def outer_measure_bounds(t_query: Tensor, t_source: Tensor) -> tuple[Tensor, Tensor]:
    """Source edge indices that bracket each query interval (the search half of :func:`outer_measure`,
    which depends on the edges only, so one search serves every weighting of the same edges).

    Args:
        t_query: (N, Q + 1) sorted query edges.
        t_source: (N, S + 1) sorted source edges.
    Returns:
        lo, hi: (N, Q) int64: the source weights of intervals ``lo .. hi - 1`` overlap query interval j.
    """
    t_source = t_source.contiguous()
    last = t_source.shape[-1] - 1
    # largest source edge index i with t_source[i] <= query start  (interval containing the start)
    lo = (torch.searchsorted(t_source, t_query[:, :-1].contiguous(), right=True) - 1).clamp(0, last)
    # smallest source edge index i with t_source[i] >= query end  (end of the interval containing it)
    hi = torch.searchsorted(t_source, t_query[:, 1:].contiguous(), right=False).clamp(0, last)
    return lo, hi


def outer_measure(
    t_query: Tensor, t_source: Tensor, w_source: Tensor, bounds: tuple[Tensor, Tensor] | None = None
) -> Tensor:
    """Total source weight of the source intervals that overlap each query interval.

    Args:
        t_query: (N, Q + 1) sorted query edges.
        t_source: (N, S + 1) sorted source edges.
        w_source: (N, S) non-negative source weights.
        bounds: :func:`outer_measure_bounds` of the same edges, if already computed.
    Returns:
        (N, Q) outer measure (mip-NeRF 360 eq. 12).
    """
    lo, hi = outer_measure_bounds(t_query, t_source) if bounds is None else bounds
    cum = torch.cat([torch.zeros_like(w_source[:, :1]), torch.cumsum(w_source, dim=-1)], dim=-1)
    return (torch.gather(cum, 1, hi) - torch.gather(cum, 1, lo)).clamp(min=0.0)


def outer_measure_reference(t_query: Tensor, t_source: Tensor, w_source: Tensor) -> Tensor:
    """Slow reference of :func:`outer_measure`: sum of weights of intervals with positive overlap."""
    n, q = t_query.shape[0], t_query.shape[1] - 1
    out = torch.zeros(n, q, dtype=w_source.dtype)
    for r in range(n):
        for j in range(q):
            a, b = float(t_query[r, j]), float(t_query[r, j + 1])
            total = 0.0
            for i in range(w_source.shape[1]):
                s0, s1 = float(t_source[r, i]), float(t_source[r, i + 1])
                if s1 > a and s0 < b:
                    total += float(w_source[r, i])
            out[r, j] = total
    return out


def interlevel_loss(
    t_main: Tensor, w_main: Tensor, t_proposal: Tensor, w_proposal: Tensor,
    bounds: tuple[Tensor, Tensor] | None = None,
) -> Tensor:
    """mip-NeRF 360 proposal loss: mean over rays of sum ``max(0, w - outer)^2 / (w + eps)``.

    The main weights are detached: only the proposal learns from this loss.

    Args:
        t_main: (N, S + 1) main edges; w_main: (N, S) main weights.
        t_proposal: (N, P + 1) proposal edges; w_proposal: (N, P) proposal weights.
        bounds: ``outer_measure_bounds(t_main, t_proposal)`` if already computed (the renderer's skip
            test searches the same edges).
    Returns:
        () scalar.
    """
    w = w_main.detach()
    outer = outer_measure(t_main.detach(), t_proposal.detach(), w_proposal, bounds)
    return ((w - outer).clamp(min=0.0).square() / (w + INTERLEVEL_EPS)).sum(dim=-1).mean()


class ProposalNetwork(nn.Module):
    """Density-only tri-plane: (P, 3) points -> (P,) density.

    Args:
        resolutions, base_resolution, num_features: of its :class:`TriPlaneField`.
        hidden: width of its one-hidden-layer head.
        bbox: (2, 3) scene box.
        density_activation: a key of ``dofnerf.ops.volume.DENSITY_ACTIVATIONS``.
    """

    def __init__(
        self,
        resolutions: Sequence[int],
        base_resolution: int,
        num_features: int,
        hidden: int,
        bbox: Tensor,
        density_activation: str = "trunc_exp",
    ) -> None:
        super().__init__()
        self.field = TriPlaneField(resolutions, base_resolution, num_features, bbox)
        self.head = nn.Sequential(
            nn.Linear(self.field.output_dim, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 1)
        )
        self.density_activation = density_activation

    def forward(self, points: Tensor) -> Tensor:
        raw = self.head(self.field(points)).squeeze(-1)
        return activate_density(raw, self.density_activation)
