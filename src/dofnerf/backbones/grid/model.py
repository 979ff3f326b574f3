"""The fast grid backbone: tri-plane field + occupancy grid + proposal sampler, pure PyTorch.

Per batch of rays (see docs/backbones.md for the design and the figures):

1. proposal: ``num_proposal_samples`` stratified intervals on [near, far]; the tiny density-only
   proposal grid is evaluated at their midpoints that lie in occupied cells (others: density 0);
2. main samples: ``num_samples`` intervals drawn by inverse-CDF sampling of the proposal's weights;
3. skipping: a main sample is sent to the field only if its cell is occupied and the proposal puts at
   least ``min_proposal_weight`` of weight on it; its colour decoder runs only where the main
   compositing weight is at least ``min_color_weight``;
4. compositing with ``dofnerf.ops.volume``; the interlevel loss trains the proposal against the main
   weights, plane TV regularises both grids.

``stats['field_evals_per_ray']`` counts the main-field (grid lookup + density decoder) evaluations
actually made per ray, averaged over the batch.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import torch
from torch import Tensor, nn

from dofnerf.api import Backbone, Rays, RenderOutput, SceneInfo
from dofnerf.backbones.grid.field import TriPlaneField
from dofnerf.backbones.grid.occupancy import OccupancyGrid
from dofnerf.backbones.grid.proposal import ProposalNetwork, interlevel_loss, outer_measure
from dofnerf.errors import ConfigError
from dofnerf.ops.encoding import encoding_dim, positional_encoding
from dofnerf.ops.sampling import sample_pdf, stratified_t
from dofnerf.ops.volume import (
    DENSITY_ACTIVATIONS,
    accumulation,
    activate_density,
    alpha_from_density,
    composite,
    expected_t,
    ray_disparity,
    sample_deltas,
    weights_from_alpha,
)

#: Default learning rates per parameter group (Adam), used by the optimiser when the config does not
#: set ``optim.lr.<group>``. Grids take a much higher rate than MLPs (TensoRF / K-Planes practice).
#: Tuned with ``python -m dofnerf.backbones.grid.fitcheck`` (2e-2 / 5e-3 plateaued near 20 dB there).
DEFAULT_LRS: dict[str, float] = {"field": 6e-3, "decoder": 1.5e-3, "proposal": 6e-3}


class GridDecoder(nn.Module):
    """Small MLP decoder: features -> (raw density, geometry code) and (code, dir enc) -> rgb."""

    def __init__(self, in_dim: int, dir_dim: int, hidden: int, geo_features: int) -> None:
        super().__init__()
        self.density_net = nn.Sequential(
            nn.Linear(in_dim, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 1 + geo_features)
        )
        self.color_net = nn.Sequential(
            nn.Linear(geo_features + dir_dim, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 3)
        )

    def density(self, features: Tensor) -> tuple[Tensor, Tensor]:
        """(K, F) -> raw density (K,), geometry code (K, G)."""
        out = self.density_net(features)
        return out[:, 0], out[:, 1:]

    def color(self, geo: Tensor, dir_enc: Tensor) -> Tensor:
        """(K, G), (K, D) -> rgb (K, 3) in (0, 1)."""
        return torch.sigmoid(self.color_net(torch.cat([geo, dir_enc], dim=-1)))


def _scatter_flat(size: int, index: Tensor, values: Tensor) -> Tensor:
    """Zeros of shape (size, *values.shape[1:]) with ``values`` at ``index`` (differentiable)."""
    out = values.new_zeros((size, *values.shape[1:]))
    return out.index_put((index,), values)


class GridBackbone(Backbone):
    """Tri-plane grid backbone (see module docstring).

    Args:
        scene_info: added by the framework (bbox, NDC flag, ndc_near).
        resolutions: final plane resolution of each scale, each ``(base_resolution - 1) * 2**k + 1``.
        base_resolution: plane resolution at the start of the coarse-to-fine schedule.
        upsample_steps: training steps at which the level goes up by one; the field starts at
            ``max_level - len(upsample_steps)`` (empty: full resolution from step 0).
        num_features: feature channels per scale.
        hidden: decoder width; geo_features: geometry code width; dir_freqs: view-dir frequencies.
        density_activation: ``relu`` | ``softplus`` | ``trunc_exp``.
        num_proposal_samples: proposal intervals per ray; num_samples: main intervals per ray.
        proposal_resolution, proposal_features, proposal_hidden: the proposal grid (fixed resolution).
        occupancy: whether to use the occupancy grid; occupancy_resolution: its cells per axis;
        occupancy_update_every / occupancy_warmup_steps: update cadence and first update step;
        occupancy_ema_decay, occupancy_alpha_threshold: see :class:`OccupancyGrid`.
        min_proposal_weight: main samples on which the proposal puts less weight are skipped.
        min_color_weight: main samples with a smaller compositing weight get no colour evaluation.
        interlevel_weight: weight of the proposal (interlevel) loss.
        tv_weight: weight of plane total variation (both grids).
        perturb: stratified / random sampling when training.
    """

    def __init__(
        self,
        scene_info: SceneInfo,
        resolutions: Sequence[int] = (65, 129),
        base_resolution: int = 17,
        upsample_steps: Sequence[int] = (200, 400, 800),
        num_features: int = 16,
        hidden: int = 64,
        geo_features: int = 15,
        dir_freqs: int = 2,
        density_activation: str = "trunc_exp",
        num_proposal_samples: int = 48,
        num_samples: int = 24,
        proposal_resolution: int = 65,
        proposal_features: int = 8,
        proposal_hidden: int = 16,
        occupancy: bool = True,
        occupancy_resolution: int = 64,
        occupancy_update_every: int = 16,
        occupancy_warmup_steps: int = 256,
        occupancy_ema_decay: float = 0.95,
        occupancy_alpha_threshold: float = 0.01,
        min_proposal_weight: float = 1e-4,
        min_color_weight: float = 1e-4,
        interlevel_weight: float = 1.0,
        tv_weight: float = 1e-4,
        perturb: bool = True,
    ) -> None:
        super().__init__()
        resolutions = [int(r) for r in resolutions]
        upsample_steps = [int(s) for s in upsample_steps]
        _check_config(
            resolutions=resolutions, base_resolution=base_resolution, upsample_steps=upsample_steps,
            num_features=num_features, hidden=hidden, geo_features=geo_features, dir_freqs=dir_freqs,
            density_activation=density_activation, num_proposal_samples=num_proposal_samples,
            num_samples=num_samples, proposal_resolution=proposal_resolution,
            proposal_features=proposal_features, proposal_hidden=proposal_hidden,
            occupancy_resolution=occupancy_resolution, occupancy_update_every=occupancy_update_every,
            occupancy_warmup_steps=occupancy_warmup_steps, occupancy_ema_decay=occupancy_ema_decay,
            occupancy_alpha_threshold=occupancy_alpha_threshold,
            min_proposal_weight=min_proposal_weight, min_color_weight=min_color_weight,
            interlevel_weight=interlevel_weight, tv_weight=tv_weight,
        )
        self.scene_info = scene_info
        bbox = torch.tensor(scene_info.scene_bbox, dtype=torch.float32)
        self.field = TriPlaneField(resolutions, base_resolution, num_features, bbox)
        if len(upsample_steps) > self.field.max_level:
            raise ConfigError(
                f"backbone.upsample_steps={upsample_steps!r}: at most {self.field.max_level} steps for "
                f"resolutions {resolutions} from base_resolution {base_resolution}"
            )
        self.upsample_steps = sorted(upsample_steps)
        self.initial_level = self.field.max_level - len(self.upsample_steps)
        self.field.set_level(self.initial_level)
        self.dir_freqs = int(dir_freqs)
        self.decoder = GridDecoder(
            self.field.output_dim, encoding_dim(3, self.dir_freqs), int(hidden), int(geo_features)
        )
        self.proposal = ProposalNetwork(
            [int(proposal_resolution)], int(proposal_resolution), int(proposal_features),
            int(proposal_hidden), bbox, density_activation,
        )
        self.use_occupancy = bool(occupancy)
        self.occupancy = OccupancyGrid(
            bbox, int(occupancy_resolution), float(occupancy_ema_decay), float(occupancy_alpha_threshold)
        )
        self.occupancy_update_every = int(occupancy_update_every)
        self.occupancy_warmup_steps = int(occupancy_warmup_steps)
        self.density_activation = density_activation
        self.num_proposal_samples = int(num_proposal_samples)
        self.num_samples = int(num_samples)
        self.min_proposal_weight = float(min_proposal_weight)
        self.min_color_weight = float(min_color_weight)
        self.interlevel_weight = float(interlevel_weight)
        self.tv_weight = float(tv_weight)
        self.perturb = bool(perturb)

    # -- contract -----------------------------------------------------------------------------

    @staticmethod
    def default_lrs() -> dict[str, float]:
        """Suggested Adam learning rate per parameter group (used where config sets none)."""
        return dict(DEFAULT_LRS)

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        return {
            "field": list(self.field.parameters()),
            "decoder": list(self.decoder.parameters()),
            "proposal": list(self.proposal.parameters()),
        }

    def on_train_step(self, step: int) -> None:
        """Coarse-to-fine level for ``step`` (function-preserving upsample) and occupancy updates."""
        level = self.initial_level + sum(1 for s in self.upsample_steps if step >= s)
        if level > int(self.field.level):
            self.field.set_level(level)
        if (
            self.use_occupancy
            and step >= self.occupancy_warmup_steps
            and step % self.occupancy_update_every == 0
        ):
            self.occupancy.update(self.density)

    def extra_losses(
        self, output: RenderOutput, batch: Mapping[str, Any], *, step: int
    ) -> dict[str, Tensor]:
        losses: dict[str, Tensor] = {}
        ex = output.extras
        if self.interlevel_weight > 0 and "proposal_weights" in ex:
            losses["interlevel"] = self.interlevel_weight * interlevel_loss(
                ex["t_edges"], ex["weights"], ex["proposal_edges"], ex["proposal_weights"]
            )
        if self.tv_weight > 0:
            losses["tv"] = self.tv_weight * (
                self.field.total_variation() + self.proposal.field.total_variation()
            )
        return losses

    # -- field --------------------------------------------------------------------------------

    def density(self, points: Tensor) -> Tensor:
        """Main-field density at (P, 3) points: (P,)."""
        raw, _ = self.decoder.density(self.field(points))
        return activate_density(raw, self.density_activation)

    def _occupied(self, points: Tensor) -> Tensor:
        if not self.use_occupancy:
            return torch.ones(points.shape[0], dtype=torch.bool, device=points.device)
        return self.occupancy.query(points)

    # -- rendering ----------------------------------------------------------------------------

    def forward(self, rays: Rays, *, training: bool = False) -> RenderOutput:
        jitter = bool(training and self.perturb)
        n = len(rays)
        o, d = rays.origins, rays.directions
        dir_norm = torch.linalg.vector_norm(d, dim=-1)

        # 1. proposal intervals on [near, far], density only in occupied cells
        sp = self.num_proposal_samples
        t_prop = stratified_t(rays.near, rays.far, sp + 1, perturb=jitter)
        t_prop = torch.cat([rays.near[:, None], t_prop[:, 1:-1], rays.far[:, None]], dim=-1)
        mid_prop = 0.5 * (t_prop[:, 1:] + t_prop[:, :-1])
        pts_prop = (o[:, None, :] + mid_prop[..., None] * d[:, None, :]).reshape(-1, 3)
        occ_prop = self._occupied(pts_prop)
        idx_prop = occ_prop.nonzero().squeeze(-1)
        sigma_prop = _scatter_flat(n * sp, idx_prop, self.proposal(pts_prop[idx_prop])).view(n, sp)
        deltas_prop = sample_deltas(t_prop[:, :-1], t_prop[:, -1], dir_norm)
        w_prop, _ = weights_from_alpha(alpha_from_density(sigma_prop, deltas_prop))

        # 2. main intervals from the proposal's weights
        sm = self.num_samples
        with torch.no_grad():
            w_prop_d = w_prop.detach()
            t_main = sample_pdf(t_prop, w_prop_d, sm + 1, deterministic=not jitter)
            t_main = torch.sort(t_main, dim=-1).values
            prop_mass = outer_measure(t_main, t_prop, w_prop_d)  # (N, sm)
        mid_main = 0.5 * (t_main[:, 1:] + t_main[:, :-1])
        pts_main = (o[:, None, :] + mid_main[..., None] * d[:, None, :]).reshape(-1, 3)

        # 3. skip empty cells and samples the proposal gives (almost) no weight
        keep = self._occupied(pts_main) & (prop_mass.reshape(-1) >= self.min_proposal_weight)
        idx = keep.nonzero().squeeze(-1)
        raw, geo = self.decoder.density(self.field(pts_main[idx]))
        sigma = _scatter_flat(n * sm, idx, activate_density(raw, self.density_activation)).view(n, sm)
        deltas = sample_deltas(t_main[:, :-1], t_main[:, -1], dir_norm)
        weights, _ = weights_from_alpha(alpha_from_density(sigma, deltas))

        # 4. colour only where the sample contributes
        contributes = weights.detach().reshape(-1)[idx] >= self.min_color_weight
        idx_c = idx[contributes]
        ray_of = torch.div(idx_c, sm, rounding_mode="floor")
        dir_enc = positional_encoding(rays.viewdirs, self.dir_freqs)
        rgb_c = self.decoder.color(geo[contributes], dir_enc[ray_of])
        values = _scatter_flat(n * sm, idx_c, rgb_c).view(n, sm, 3)

        rgb = composite(values, weights)
        acc = accumulation(weights)
        t_hit = expected_t(weights, mid_main, rays.far)
        disparity = ray_disparity(t_hit, ndc=rays.ndc, ndc_near=rays.ndc_near)
        denom = float(max(n, 1))
        stats = {
            "field_evals_per_ray": float(idx.numel()) / denom,
            "color_evals_per_ray": float(idx_c.numel()) / denom,
            "proposal_evals_per_ray": float(idx_prop.numel()) / denom,
            "occupied_fraction": self.occupancy.occupied_fraction() if self.use_occupancy else 1.0,
            "grid_level": float(int(self.field.level)),
        }
        return RenderOutput(
            rgb=rgb,
            disparity=disparity,
            acc=acc,
            extras={
                "weights": weights,
                "t_samples": mid_main,
                "t_edges": t_main,
                "proposal_weights": w_prop,
                "proposal_edges": t_prop,
            },
            stats=stats,
        )


def _check_config(**cfg: Any) -> None:
    def need(ok: bool, key: str, expected: str) -> None:
        if not ok:
            raise ConfigError(f"backbone.{key}={cfg[key]!r}: expected {expected}")

    def pos_int(key: str) -> None:
        need(isinstance(cfg[key], int) and not isinstance(cfg[key], bool) and cfg[key] >= 1, key,
             "a positive integer")

    for key in ("base_resolution", "num_features", "hidden", "geo_features", "num_proposal_samples",
                "num_samples", "proposal_resolution", "proposal_features", "proposal_hidden",
                "occupancy_resolution", "occupancy_update_every"):
        pos_int(key)
    need(cfg["base_resolution"] >= 2, "base_resolution", "an integer >= 2")
    need(cfg["proposal_resolution"] >= 2, "proposal_resolution", "an integer >= 2")
    need(isinstance(cfg["dir_freqs"], int) and cfg["dir_freqs"] >= 0, "dir_freqs", "an integer >= 0")
    need(isinstance(cfg["occupancy_warmup_steps"], int) and cfg["occupancy_warmup_steps"] >= 0,
         "occupancy_warmup_steps", "an integer >= 0")
    need(len(cfg["resolutions"]) >= 1, "resolutions", "a non-empty list")
    base = cfg["base_resolution"]
    for r in cfg["resolutions"]:
        ratio = (r - 1) / (base - 1)
        ok = r >= base and ratio == 2 ** round(math.log2(ratio))
        need(ok, "resolutions", f"values (base_resolution - 1) * 2**k + 1 (base_resolution={base})")
    need(all(s >= 0 for s in cfg["upsample_steps"]), "upsample_steps", "non-negative steps")
    need(cfg["density_activation"] in DENSITY_ACTIVATIONS, "density_activation",
         f"one of {sorted(DENSITY_ACTIVATIONS)}")
    need(0.0 <= cfg["occupancy_ema_decay"] < 1.0, "occupancy_ema_decay", "a value in [0, 1)")
    need(0.0 < cfg["occupancy_alpha_threshold"] < 1.0, "occupancy_alpha_threshold", "a value in (0, 1)")
    for key in ("min_proposal_weight", "min_color_weight", "interlevel_weight", "tv_weight"):
        need(float(cfg[key]) >= 0.0, key, "a non-negative number")
