"""The fast grid backbone: tri-plane fields + occupancy grid + importance sampler, pure PyTorch.

Two factorised tri-plane fields (:class:`~dofnerf.backbones.grid.field.TriPlaneField`) share one
coarse-to-fine schedule: a *density* field with few channels, read at every sample, and an
*appearance* field with more channels, read only where a sample contributes (TensoRF's split). Per
batch of rays (docs/backbones.md has the design and the figures):

1. sampler pass: ``num_coarse_samples`` stratified intervals on [near, far]. Their density comes from
   the main density field itself, forward only, without gradient (``sampler: field``, the default:
   no second grid, 9% less time per step than the proposal grid and within 0.03 dB of it from step
   400 on with parameter averages, docs/backbones.md) or from a tiny
   density-only proposal grid trained with the interlevel loss (``sampler: proposal``, mip-NeRF 360).
   Midpoints in unoccupied cells get density 0 without a lookup;
2. main samples: ``num_samples`` intervals drawn by inverse-CDF sampling of the sampler's weights, a
   fraction ``pdf_padding`` (0.8) of each ray's mass spread uniformly over the depths the sampler has not
   ruled out, so that the main field keeps getting gradient between the sampler's peaks;
3. skipping: a main sample is sent to the density field only if its cell is occupied and the sampler
   puts at least ``min_proposal_weight`` of weight on it; the appearance field and colour decoder run
   only where the main compositing weight is at least ``min_color_weight``;
4. compositing with ``dofnerf.ops.volume``; plane TV regularises the grids, the distortion loss pulls
   each ray's weight into one surface (and the interlevel loss trains the proposal grid when there is
   one).

Figures per ray in ``stats``: ``sampler_evals_per_ray`` (sampler-pass density lookups),
``fine_evals_per_ray`` (main samples with gradient), ``field_evals_per_ray`` (their sum: every density
evaluation made, comparable with NeRF's coarse + fine count) and ``color_evals_per_ray``.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import torch
from torch import Tensor, nn

from dofnerf.api import Backbone, Rays, RenderOutput, SceneInfo
from dofnerf.backbones.grid.config import GRID_DEFAULTS
from dofnerf.backbones.grid.field import TriPlaneField, plane_total_variation
from dofnerf.backbones.grid.occupancy import OccupancyGrid
from dofnerf.backbones.grid.proposal import ProposalNetwork, interlevel_loss, outer_measure, outer_measure_bounds
from dofnerf.errors import ConfigError
from dofnerf.ops.encoding import encoding_dim, positional_encoding
from dofnerf.ops.sampling import sample_pdf, stratified_t
from dofnerf.ops.volume import (
    DENSITY_ACTIVATIONS,
    accumulation,
    activate_density,
    alpha_from_density,
    composite,
    distortion_loss,
    expected_t,
    ray_disparity,
    sample_deltas,
    weights_from_alpha,
)

#: Default learning rates per parameter group (Adam), used by the optimiser when the config does not
#: set ``train.group_lr.<group>``. Grids take a much higher rate than MLPs (TensoRF / K-Planes practice).
#: Tuned on the built-in default scene with the fit check (docs/backbones.md, "Parameter groups").
DEFAULT_LRS: dict[str, float] = {"field": 3.6e-2, "decoder": 6e-3, "proposal": 3.6e-2}

#: Adam settings of the grid's groups (instant-ngp's): beta2 0.99 follows the second moment of a grid node
#: within about a hundred steps (0.999 remembers the large gradients of the first steps for about 1000,
#: most of a CPU run), and eps 1e-15 stays below the gradient of a rarely hit node, where 1e-8 would damp
#: its updates. The fit check always used them; on the built-in default scene they give +0.03 dB at steps
#: 500-600 of a grid_cpu run over NeRF's (0.999, 1e-8) (docs/backbones.md).
GRID_ADAM: dict[str, Any] = {"betas": (0.9, 0.99), "eps": 1e-15}

#: Smallest ray length (far - near, ray-parameter units) by which the distortion loss's sample edges are
#: normalised to [0, 1]; guards a division by zero on a degenerate ray with near == far.
MIN_RAY_SPAN = 1e-6

#: The samplers of step 1 (see the module docstring).
SAMPLERS = ("field", "proposal")


class GridDecoder(nn.Module):
    """Two small heads: density features -> raw density; appearance features + view dir -> rgb.

    Args:
        density_dim, appearance_dim, dir_dim: input widths.
        density_hidden: hidden width of the density head (0: one linear layer).
        hidden: hidden width of the colour head.
    """

    def __init__(self, density_dim: int, appearance_dim: int, dir_dim: int, density_hidden: int, hidden: int) -> None:
        super().__init__()
        if density_hidden > 0:
            self.density_net = nn.Sequential(
                nn.Linear(density_dim, density_hidden), nn.ReLU(inplace=True), nn.Linear(density_hidden, 1)
            )
        else:
            self.density_net = nn.Sequential(nn.Linear(density_dim, 1))
        self.color_net = nn.Sequential(
            nn.Linear(appearance_dim + dir_dim, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 3)
        )

    def density(self, features: Tensor) -> Tensor:
        """(K, Fd) density features -> (K,) raw density."""
        return self.density_net(features)[:, 0]

    def color(self, features: Tensor, dir_enc: Tensor) -> Tensor:
        """(K, Fa), (K, D) -> rgb (K, 3) in (0, 1)."""
        return torch.sigmoid(self.color_net(torch.cat([features, dir_enc], dim=-1)))


def _scatter_flat(size: int, index: Tensor, values: Tensor) -> Tensor:
    """Zeros of shape (size, *values.shape[1:]) with ``values`` at ``index`` (differentiable)."""
    out = values.new_zeros((size, *values.shape[1:]))
    return out.index_put((index,), values)


def padded_weights(weights: Tensor, padding: float) -> Tensor:
    """Sampling weights with a fraction ``padding`` of each ray's mass spread uniformly over its bins.

    Args:
        weights: (N, B) non-negative weights.
        padding: in [0, 1).
    Returns:
        (N, B) weights summing to the same total per ray (all-zero rays stay zero: sample_pdf then
        samples uniformly).
    """
    total = weights.sum(dim=-1, keepdim=True)
    return (1.0 - padding) * weights + padding * total / weights.shape[-1]


class GridBackbone(Backbone):
    """Tri-plane grid backbone (see module docstring).

    Args:
        scene_info: added by the framework (bbox, NDC flag, ndc_near).
        resolutions: final plane resolution of each scale, each ``(base_resolution - 1) * 2**k + 1``.
        base_resolution: plane resolution at the start of the coarse-to-fine schedule.
        upsample_steps: training steps at which the level goes up by one; the fields start at
            ``max_level - len(upsample_steps)`` (empty: full resolution from step 0).
        density_features: channels per scale of the density field (read at every sample).
        appearance_features: channels per scale of the appearance field (read where samples contribute).
        density_hidden: hidden width of the density head (0: linear); hidden: colour head width;
        dir_freqs: view-direction frequencies.
        density_activation: ``relu`` | ``softplus`` | ``trunc_exp``.
        sampler: ``field`` (sampler pass on the density field) | ``proposal`` (a proposal grid).
        num_coarse_samples: sampler-pass intervals per ray; num_samples: main intervals per ray (at the
            final coarse-to-fine level).
        level_sample_fractions: the fraction of both interval counts used at each level before the
            final one, in order from the first: entry k applies until the k-th of ``upsample_steps``
            (counts ``max(1, round(fraction * count))``). A plane of ``(base - 1) * 2**l + 1`` nodes
            holds no detail that more samples would resolve, so the coarse levels take fewer (default
            [0.5, 0.75]: 16 / 12 and 24 / 18 intervals instead of 32 / 24; about 2 s less in the first
            200 steps of a CPU run, docs/backbones.md). Empty: the final counts at every level. The
            counts follow the level in training and rendering alike.
        pdf_padding: fraction of each ray's sampling mass spread uniformly (exploration), in [0, 1).
        proposal_resolution, proposal_features, proposal_hidden: the proposal grid (``sampler: proposal``).
        occupancy: whether to use the occupancy grid; occupancy_resolution: its cells per axis;
        occupancy_update_every / occupancy_warmup_steps: update cadence and first update step;
        occupancy_update_parts: an update after the first refreshes one of this many interleaved cell
            subsets (every cell decays at every update), so each costs ``1 / parts`` of a full pass;
        occupancy_ema_decay, occupancy_alpha_threshold: see :class:`OccupancyGrid`.
        min_proposal_weight: main samples on which the sampler puts less weight are skipped.
        min_color_weight: main samples with a smaller compositing weight get no colour evaluation.
        interlevel_weight: weight of the proposal (interlevel) loss (``sampler: proposal``).
        tv_weight: weight of plane total variation (all grids).
        distortion_weight: weight of the distortion loss on the main weights (mip-NeRF 360;
            :func:`dofnerf.ops.volume.distortion_loss`, on t normalised to [0, 1] per ray).
        perturb: stratified / random sampling when training.
    """

    def __init__(
        self,
        scene_info: SceneInfo,
        resolutions: Sequence[int] = tuple(GRID_DEFAULTS.resolutions),
        base_resolution: int = GRID_DEFAULTS.base_resolution,
        appearance_resolutions: Sequence[int] | None = GRID_DEFAULTS.appearance_resolutions,
        upsample_steps: Sequence[int] = tuple(GRID_DEFAULTS.upsample_steps),
        density_features: int = GRID_DEFAULTS.density_features,
        appearance_features: int = GRID_DEFAULTS.appearance_features,
        density_hidden: int = GRID_DEFAULTS.density_hidden,
        hidden: int = GRID_DEFAULTS.hidden,
        dir_freqs: int = GRID_DEFAULTS.dir_freqs,
        density_activation: str = GRID_DEFAULTS.density_activation,
        sampler: str = GRID_DEFAULTS.sampler,
        num_coarse_samples: int = GRID_DEFAULTS.num_coarse_samples,
        num_samples: int = GRID_DEFAULTS.num_samples,
        level_sample_fractions: Sequence[float] = tuple(GRID_DEFAULTS.level_sample_fractions),
        pdf_padding: float = GRID_DEFAULTS.pdf_padding,
        proposal_resolution: int = GRID_DEFAULTS.proposal_resolution,
        proposal_features: int = GRID_DEFAULTS.proposal_features,
        proposal_hidden: int = GRID_DEFAULTS.proposal_hidden,
        occupancy: bool = GRID_DEFAULTS.occupancy,
        occupancy_resolution: int = GRID_DEFAULTS.occupancy_resolution,
        occupancy_update_every: int = GRID_DEFAULTS.occupancy_update_every,
        occupancy_update_parts: int = GRID_DEFAULTS.occupancy_update_parts,
        occupancy_warmup_steps: int = GRID_DEFAULTS.occupancy_warmup_steps,
        occupancy_ema_decay: float = GRID_DEFAULTS.occupancy_ema_decay,
        occupancy_alpha_threshold: float = GRID_DEFAULTS.occupancy_alpha_threshold,
        min_proposal_weight: float = GRID_DEFAULTS.min_proposal_weight,
        min_color_weight: float = GRID_DEFAULTS.min_color_weight,
        interlevel_weight: float = GRID_DEFAULTS.interlevel_weight,
        tv_weight: float = GRID_DEFAULTS.tv_weight,
        distortion_weight: float = GRID_DEFAULTS.distortion_weight,
        perturb: bool = GRID_DEFAULTS.perturb,
    ) -> None:
        super().__init__()
        resolutions = [int(r) for r in resolutions]
        appearance_resolutions = (
            resolutions if appearance_resolutions is None else [int(r) for r in appearance_resolutions]
        )
        upsample_steps = [int(s) for s in upsample_steps]
        level_sample_fractions = [float(f) for f in level_sample_fractions]
        _check_config(
            resolutions=resolutions, base_resolution=base_resolution, upsample_steps=upsample_steps,
            appearance_resolutions=appearance_resolutions,
            density_features=density_features, appearance_features=appearance_features,
            density_hidden=density_hidden, hidden=hidden, dir_freqs=dir_freqs,
            density_activation=density_activation, sampler=sampler, num_coarse_samples=num_coarse_samples,
            num_samples=num_samples, level_sample_fractions=level_sample_fractions, pdf_padding=pdf_padding,
            proposal_resolution=proposal_resolution,
            proposal_features=proposal_features, proposal_hidden=proposal_hidden,
            occupancy_resolution=occupancy_resolution, occupancy_update_every=occupancy_update_every,
            occupancy_update_parts=occupancy_update_parts, occupancy_warmup_steps=occupancy_warmup_steps,
            occupancy_ema_decay=occupancy_ema_decay,
            occupancy_alpha_threshold=occupancy_alpha_threshold,
            min_proposal_weight=min_proposal_weight, min_color_weight=min_color_weight,
            interlevel_weight=interlevel_weight, tv_weight=tv_weight, distortion_weight=distortion_weight,
        )
        self.scene_info = scene_info
        bbox = torch.tensor(scene_info.scene_bbox, dtype=torch.float32)
        self.density_field = TriPlaneField(resolutions, base_resolution, int(density_features), bbox)
        self.appearance_field = TriPlaneField(appearance_resolutions, base_resolution, int(appearance_features), bbox)
        max_level = max(field.max_level for field in self.fields)
        if len(upsample_steps) > max_level:
            raise ConfigError(
                f"backbone.upsample_steps={upsample_steps!r}: at most {max_level} steps for "
                f"resolutions {resolutions} from base_resolution {base_resolution}"
            )
        self.upsample_steps = sorted(upsample_steps)
        self.initial_level = max_level - len(self.upsample_steps)
        for field in self.fields:
            field.set_level(self.initial_level)
        self.dir_freqs = int(dir_freqs)
        self.decoder = GridDecoder(
            self.density_field.output_dim, self.appearance_field.output_dim,
            encoding_dim(3, self.dir_freqs), int(density_hidden), int(hidden),
        )
        # sampler "proposal": a proposal grid; "field": None (the density field samples itself)
        self.proposal = (
            ProposalNetwork(
                [int(proposal_resolution)], int(proposal_resolution), int(proposal_features),
                int(proposal_hidden), bbox, density_activation,
            )
            if sampler == "proposal"
            else None
        )
        self.use_occupancy = bool(occupancy)
        self.occupancy = OccupancyGrid(
            bbox, int(occupancy_resolution), float(occupancy_ema_decay), float(occupancy_alpha_threshold),
            num_parts=int(occupancy_update_parts),
        )
        self.occupancy_update_every = int(occupancy_update_every)
        self.occupancy_warmup_steps = int(occupancy_warmup_steps)
        self.density_activation = density_activation
        self.num_coarse_samples = int(num_coarse_samples)
        self.num_samples = int(num_samples)
        if len(level_sample_fractions) > len(self.upsample_steps):
            raise ConfigError(
                f"backbone.level_sample_fractions={level_sample_fractions!r}: at most one fraction per level "
                f"before the last ({len(self.upsample_steps)} with upsample_steps={self.upsample_steps!r})"
            )
        self.level_samples = [
            (max(1, round(f * self.num_coarse_samples)), max(1, round(f * self.num_samples)))
            for f in level_sample_fractions
        ]
        self.pdf_padding = float(pdf_padding)
        self.min_proposal_weight = float(min_proposal_weight)
        self.min_color_weight = float(min_color_weight)
        self.interlevel_weight = float(interlevel_weight)
        self.tv_weight = float(tv_weight)
        self.distortion_weight = float(distortion_weight)
        self.perturb = bool(perturb)

    @property
    def fields(self) -> tuple[TriPlaneField, TriPlaneField]:
        """The two main fields (density, appearance); they share the coarse-to-fine level."""
        return (self.density_field, self.appearance_field)

    @property
    def level(self) -> int:
        """The current coarse-to-fine level."""
        return max(int(field.level) for field in self.fields)

    # -- contract -----------------------------------------------------------------------------

    @staticmethod
    def default_lrs() -> dict[str, float]:
        """Suggested Adam learning rate per parameter group (used where config sets none)."""
        return dict(DEFAULT_LRS)

    @staticmethod
    def adam_defaults() -> dict[str, Any]:
        """Adam settings of the grid's groups: ``GRID_ADAM`` (instant-ngp's)."""
        return dict(GRID_ADAM)

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        groups = {
            "field": [*self.density_field.parameters(), *self.appearance_field.parameters()],
            "decoder": list(self.decoder.parameters()),
        }
        if self.proposal is not None:
            groups["proposal"] = list(self.proposal.parameters())
        return groups

    def on_train_step(self, step: int) -> bool:
        """Coarse-to-fine level for ``step`` (function-preserving upsample) and occupancy updates.

        Returns whether the planes were upsampled (parameters rewritten outside the optimiser)."""
        level = self.initial_level + sum(1 for s in self.upsample_steps if step >= s)
        upsampled = False
        if level > self.level:
            for field in self.fields:
                upsampled |= field.set_level(level)
        if (
            self.use_occupancy
            and step >= self.occupancy_warmup_steps
            and step % self.occupancy_update_every == 0
        ):
            self.occupancy.update(self.density)
        return upsampled

    def extra_losses(
        self, output: RenderOutput, batch: Mapping[str, Any], *, step: int
    ) -> dict[str, Tensor]:
        losses: dict[str, Tensor] = {}
        ex = output.extras
        if self.interlevel_weight > 0 and "proposal_weights" in ex:  # only with the proposal sampler
            losses["interlevel"] = self.interlevel_weight * interlevel_loss(
                ex["t_edges"], ex["weights"], ex["proposal_edges"], ex["proposal_weights"],
                (ex["proposal_bounds_lo"], ex["proposal_bounds_hi"]),
            )
        if self.tv_weight > 0:
            fields = [*self.fields, *([self.proposal.field] if self.proposal is not None else [])]
            planes = [p for field in fields for p in field.effective_planes()]
            losses["tv"] = self.tv_weight * plane_total_variation(*planes)  # one autograd node for all
        if self.distortion_weight > 0:
            losses["distortion"] = self.distortion_weight * distortion_loss(
                ex["weights"], ex["s_edges"]
            ).mean()
        return losses

    def sample_counts(self) -> tuple[int, int]:
        """(sampler-pass, main) intervals per ray at the current coarse-to-fine level."""
        k = self.level - self.initial_level  # upsample steps passed
        if k < len(self.level_samples):
            return self.level_samples[k]
        return self.num_coarse_samples, self.num_samples

    # -- field --------------------------------------------------------------------------------

    def density(self, points: Tensor) -> Tensor:
        """Main-field density at (P, 3) points: (P,)."""
        return activate_density(self.decoder.density(self.density_field(points)), self.density_activation)

    def _occupied(self, points: Tensor) -> Tensor:
        if not self.use_occupancy:
            return torch.ones(points.shape[0], dtype=torch.bool, device=points.device)
        return self.occupancy.query(points)

    def _sampler_pass(self, rays: Rays, dir_norm: Tensor, jitter: bool, sc: int) -> tuple[Tensor, Tensor, int]:
        """Step 1: sampler edges (N, Sc + 1), weights (N, Sc) and the number of lookups made.

        ``dir_norm``: (N,) lengths of the ray directions (interval lengths in ray-space units); ``sc``:
        intervals per ray."""
        n = len(rays)
        o, d = rays.origins, rays.directions
        t = stratified_t(rays.near, rays.far, sc + 1, perturb=jitter)
        t = torch.cat([rays.near[:, None], t[:, 1:-1], rays.far[:, None]], dim=-1)
        mid = 0.5 * (t[:, 1:] + t[:, :-1])
        pts = (o[:, None, :] + mid[..., None] * d[:, None, :]).reshape(-1, 3)
        idx = self._occupied(pts).nonzero().squeeze(-1)
        if self.proposal is not None:
            values = self.proposal(pts[idx])
        else:
            with torch.no_grad():
                values = self.density(pts[idx])
        sigma = _scatter_flat(n * sc, idx, values).view(n, sc)
        deltas = sample_deltas(t[:, :-1], t[:, -1], dir_norm)
        w, _ = weights_from_alpha(alpha_from_density(sigma, deltas))
        return t, w, int(idx.numel())

    # -- rendering ----------------------------------------------------------------------------

    def forward(self, rays: Rays, *, training: bool = False) -> RenderOutput:
        jitter = bool(training and self.perturb)
        n = len(rays)
        o, d = rays.origins, rays.directions
        dir_norm = torch.linalg.vector_norm(d, dim=-1)

        sc, sm = self.sample_counts()

        # 1. sampler pass
        t_coarse, w_coarse, sampler_evals = self._sampler_pass(rays, dir_norm, jitter, sc)

        # 2. main intervals from the sampler's weights
        with torch.no_grad():
            w_c = w_coarse.detach()
            t_main = sample_pdf(t_coarse, padded_weights(w_c, self.pdf_padding), sm + 1, deterministic=not jitter)
            t_main = torch.sort(t_main, dim=-1).values
            bounds = outer_measure_bounds(t_main, t_coarse)  # shared with the interlevel loss
            coarse_mass = outer_measure(t_main, t_coarse, w_c, bounds)  # (N, sm)
        mid_main = 0.5 * (t_main[:, 1:] + t_main[:, :-1])
        pts_main = (o[:, None, :] + mid_main[..., None] * d[:, None, :]).reshape(-1, 3)

        # 3. skip empty cells and samples the sampler gives (almost) no weight
        keep = self._occupied(pts_main) & (coarse_mass.reshape(-1) >= self.min_proposal_weight)
        idx = keep.nonzero().squeeze(-1)
        pts_kept = pts_main[idx]
        sigma = _scatter_flat(n * sm, idx, self.density(pts_kept)).view(n, sm)
        deltas = sample_deltas(t_main[:, :-1], t_main[:, -1], dir_norm)
        weights, _ = weights_from_alpha(alpha_from_density(sigma, deltas))

        # 4. appearance and colour only where the sample contributes
        contributes = weights.detach().reshape(-1)[idx] >= self.min_color_weight
        idx_c = idx[contributes]
        ray_of = torch.div(idx_c, sm, rounding_mode="floor")
        dir_enc = positional_encoding(rays.viewdirs, self.dir_freqs)
        rgb_c = self.decoder.color(self.appearance_field(pts_kept[contributes]), dir_enc[ray_of])
        values = _scatter_flat(n * sm, idx_c, rgb_c).view(n, sm, 3)

        rgb = composite(values, weights)
        acc = accumulation(weights)
        t_hit = expected_t(weights, mid_main, rays.far)
        disparity = ray_disparity(t_hit, ndc=rays.ndc, ndc_near=rays.ndc_near)
        denom = float(max(n, 1))
        stats = {
            "sampler_evals_per_ray": sampler_evals / denom,
            "fine_evals_per_ray": float(idx.numel()) / denom,
            "field_evals_per_ray": (sampler_evals + idx.numel()) / denom,
            "color_evals_per_ray": float(idx_c.numel()) / denom,
            "occupied_fraction": self.occupancy.occupied_fraction() if self.use_occupancy else 1.0,
            "grid_level": float(self.level),
        }
        span = (rays.far - rays.near).clamp_min(MIN_RAY_SPAN)[:, None]
        extras = {"weights": weights, "t_samples": mid_main, "t_edges": t_main,
                  "s_edges": (t_main - rays.near[:, None]) / span}
        if self.proposal is not None:
            # (N, sm) int64 each: the interlevel loss reuses the skip test's search of the same edges
            extras.update(proposal_weights=w_coarse, proposal_edges=t_coarse,
                          proposal_bounds_lo=bounds[0], proposal_bounds_hi=bounds[1])
        return RenderOutput(rgb=rgb, disparity=disparity, acc=acc, extras=extras, stats=stats)


def _check_config(**cfg: Any) -> None:
    def need(ok: bool, key: str, expected: str) -> None:
        if not ok:
            raise ConfigError(f"backbone.{key}={cfg[key]!r}: expected {expected}")

    def int_at_least(key: str, low: int) -> None:
        value = cfg[key]
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= low
        need(ok, key, "a positive integer" if low == 1 else f"an integer >= {low}")

    for key in ("density_features", "appearance_features", "hidden", "num_coarse_samples", "num_samples",
                "proposal_features", "proposal_hidden", "occupancy_resolution", "occupancy_update_every",
                "occupancy_update_parts"):
        int_at_least(key, 1)
    for key in ("dir_freqs", "density_hidden", "occupancy_warmup_steps"):
        int_at_least(key, 0)
    int_at_least("base_resolution", 2)
    int_at_least("proposal_resolution", 2)
    base = cfg["base_resolution"]
    for key in ("resolutions", "appearance_resolutions"):
        need(len(cfg[key]) >= 1, key, "a non-empty list")
        for r in cfg[key]:
            ratio = (r - 1) / (base - 1)
            ok = r >= base and ratio == 2 ** round(math.log2(ratio))
            need(ok, key, f"values (base_resolution - 1) * 2**k + 1 (base_resolution={base})")
    need(all(s >= 0 for s in cfg["upsample_steps"]), "upsample_steps", "non-negative steps")
    need(all(0.0 < f <= 1.0 for f in cfg["level_sample_fractions"]), "level_sample_fractions",
         "fractions in (0, 1]")
    need(cfg["density_activation"] in DENSITY_ACTIVATIONS, "density_activation",
         f"one of {sorted(DENSITY_ACTIVATIONS)}")
    need(cfg["sampler"] in SAMPLERS, "sampler", f"one of {list(SAMPLERS)}")
    need(0.0 <= float(cfg["pdf_padding"]) < 1.0, "pdf_padding", "a value in [0, 1)")
    need(0.0 <= cfg["occupancy_ema_decay"] < 1.0, "occupancy_ema_decay", "a value in [0, 1)")
    need(0.0 < cfg["occupancy_alpha_threshold"] < 1.0, "occupancy_alpha_threshold", "a value in (0, 1)")
    for key in ("min_proposal_weight", "min_color_weight", "interlevel_weight", "tv_weight", "distortion_weight"):
        need(float(cfg[key]) >= 0.0, key, "a non-negative number")
