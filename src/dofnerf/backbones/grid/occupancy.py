"""An occupancy grid over the scene box: an EMA of the field's density per cell, used to skip samples.

instant-ngp / nerfacc style. Every ``update_every`` training steps every cell's stored value decays,
``decay * old``, and the field's density is evaluated at one uniformly jittered point in a share of the
cells; those cells' values become ``max(decay * old, new)``. The share is one of ``num_parts``
interleaved subsets (cells ``i`` with ``i % num_parts == k``, ``k`` rotating), so a cell is refreshed
every ``num_parts`` updates and an update costs ``1 / num_parts`` of a full pass; the first update
evaluates every cell (until then every cell counts as occupied). A cell
is occupied when its value exceeds ``min(density_threshold, mean value)`` (the mean keeps a young field,
whose densities are all low, from being culled entirely). Samples in unoccupied cells are not sent to
the field: their density is taken as 0.

The density threshold is derived from an opacity: a cell is empty when crossing it along its edge
would give an opacity below ``alpha_threshold``, i.e. ``sigma < -log(1 - alpha_threshold) / cell_size``
(density in units of 1 / ray-space length, the units of ``sample_deltas(..., directions_norm)``).
"""

from __future__ import annotations

import math
from typing import Callable

import torch
from torch import Tensor, nn

#: Points evaluated per chunk during an update (bounds the memory of one density call).
UPDATE_CHUNK = 65536


def cell_indices(points: Tensor, bbox: Tensor, resolution: int) -> Tensor:
    """Flat cell index of each point: (P, 3) -> (P,) int64 in [0, resolution**3).

    Points outside the box are clamped to the nearest border cell (never skipped for being outside).
    """
    lo, hi = bbox[0].to(points.dtype), bbox[1].to(points.dtype)
    ijk = ((points - lo) / (hi - lo) * resolution).floor().long().clamp(0, resolution - 1)
    return (ijk[:, 0] * resolution + ijk[:, 1]) * resolution + ijk[:, 2]


def cell_indices_reference(points: Tensor, bbox: Tensor, resolution: int) -> Tensor:
    """Slow reference of :func:`cell_indices` (one point at a time, python floats)."""
    out = []
    for p in points.double().tolist():
        idx = []
        for axis in range(3):
            lo, hi = float(bbox[0, axis]), float(bbox[1, axis])
            i = int(math.floor((p[axis] - lo) / (hi - lo) * resolution))
            idx.append(min(max(i, 0), resolution - 1))
        out.append((idx[0] * resolution + idx[1]) * resolution + idx[2])
    return torch.tensor(out, dtype=torch.int64)


class OccupancyGrid(nn.Module):
    """A (R, R, R) density EMA with a boolean occupancy mask.

    Args:
        bbox: (2, 3) scene box.
        resolution: cells per axis.
        ema_decay: per-update decay of the stored density before the max with the new value.
        alpha_threshold: opacity across one cell below which the cell counts as empty.
        num_parts: interleaved cell subsets; an update after the first refreshes one of them.
    """

    def __init__(
        self,
        bbox: Tensor,
        resolution: int = 64,
        ema_decay: float = 0.95,
        alpha_threshold: float = 0.01,
        num_parts: int = 1,
    ) -> None:
        super().__init__()
        if resolution < 1:
            raise ValueError(f"occupancy resolution must be >= 1, got {resolution}")
        if not 0.0 <= ema_decay < 1.0:
            raise ValueError(f"occupancy ema_decay must be in [0, 1), got {ema_decay}")
        if not 0.0 < alpha_threshold < 1.0:
            raise ValueError(f"occupancy alpha_threshold must be in (0, 1), got {alpha_threshold}")
        if num_parts < 1:
            raise ValueError(f"occupancy num_parts must be >= 1, got {num_parts}")
        self.num_parts = int(num_parts)
        self.resolution = int(resolution)
        self.ema_decay = float(ema_decay)
        bbox = torch.as_tensor(bbox, dtype=torch.float32).clone()
        self.register_buffer("bbox", bbox)
        cell_size = float((bbox[1] - bbox[0]).min()) / self.resolution
        self.density_threshold = -math.log1p(-alpha_threshold) / cell_size
        r = self.resolution
        self.register_buffer("density_ema", torch.zeros(r**3))
        # until the first update every cell counts as occupied
        self.register_buffer("occupied", torch.ones(r**3, dtype=torch.bool))
        self.register_buffer("num_updates", torch.zeros((), dtype=torch.int64))
        # occupied_fraction() of the current mask; recomputed after an update or a state-dict load (the
        # renderer reports it with every batch, and the mean over R^3 cells costs a pass over the mask)
        self._occupied_fraction: float | None = None

    def query(self, points: Tensor) -> Tensor:
        """Whether each (P, 3) point lies in an occupied cell: (P,) bool."""
        return self.occupied[cell_indices(points, self.bbox, self.resolution)]

    def cell_centres(self, cells: Tensor | None = None) -> Tensor:
        """(C, 3) centres of the cells with flat indices ``cells`` (C,) (default: all, in flat order);
        the inverse of :func:`cell_indices`."""
        r = self.resolution
        if cells is None:
            cells = torch.arange(r**3, device=self.bbox.device)
        ijk = torch.stack([cells // (r * r), (cells // r) % r, cells % r], dim=-1)
        unit = (ijk.to(self.bbox.dtype) + 0.5) / r
        return self.bbox[0] + unit * (self.bbox[1] - self.bbox[0])

    def cells_to_refresh(self) -> Tensor:
        """Flat indices of the cells the next update evaluates: all of them at the first update, else
        the interleaved subset ``num_updates % num_parts`` (cells ``i`` with ``i % num_parts == k``)."""
        total = self.resolution**3
        if self.num_parts == 1 or int(self.num_updates) == 0:
            return torch.arange(total, device=self.bbox.device)
        k = int(self.num_updates - 1) % self.num_parts
        return torch.arange(k, total, self.num_parts, device=self.bbox.device)

    @torch.no_grad()
    def update(self, density_fn: Callable[[Tensor], Tensor], generator: torch.Generator | None = None) -> None:
        """Decay every cell, evaluate ``density_fn`` ((P, 3) -> (P,)) at a jittered point of each cell of
        :meth:`cells_to_refresh` and take the max there; then re-threshold.

        The jitter uses ``generator`` (or the global RNG).
        """
        r = self.resolution
        extent = self.bbox[1] - self.bbox[0]
        cells = self.cells_to_refresh()
        centres = self.cell_centres(cells)
        jitter = torch.rand(
            centres.shape, generator=generator, device=centres.device, dtype=centres.dtype
        )
        points = centres + (jitter - 0.5) * extent / r
        count = points.shape[0]
        new = torch.cat([density_fn(points[i : i + UPDATE_CHUNK]).reshape(-1) for i in range(0, count, UPDATE_CHUNK)])
        new = new.to(self.density_ema.dtype)
        self.density_ema.mul_(self.ema_decay)
        self.density_ema[cells] = torch.maximum(self.density_ema[cells], new)
        threshold = min(self.density_threshold, float(self.density_ema.mean()))
        self.occupied.copy_(self.density_ema > threshold)
        self.num_updates += 1
        self._occupied_fraction = None

    def occupied_fraction(self) -> float:
        """Fraction of the cells that are occupied (cached until the mask changes)."""
        if self._occupied_fraction is None:
            self._occupied_fraction = float(self.occupied.float().mean())
        return self._occupied_fraction

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        self._occupied_fraction = None
