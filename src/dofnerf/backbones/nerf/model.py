"""The paper's NeRF backbone: positional encoding, 8 x 256 MLP with a skip, coarse + fine networks.

Architecture (Mildenhall et al. 2020, as used by DoF-NeRF):

- xyz -> positional encoding (10 frequencies, input included: 63 features);
  viewing direction -> positional encoding (4 frequencies: 27 features);
- ``depth`` ReLU layers of ``width`` units; the encoded xyz is concatenated to the output of layer
  ``skip`` (0-based, so layer skip + 1 sees width + 63 inputs);
- a density head (1 unit, raw) and a feature layer (width, no activation) on the last layer; the
  feature and the encoded direction go through one ReLU layer of width / 2 and a sigmoid rgb head;
- a coarse network on ``n_coarse`` stratified samples and a separate fine network on those plus
  ``n_fine`` samples drawn from the coarse weights (hierarchical sampling), sorted together.

Speed-ups that leave the function unchanged:

- the view-direction encoding, and its product with the direction half of the colour layer's
  weight, are computed once per ray, not once per sample (the colour layer's input is
  ``[feature, dir_enc]``, so its pre-activation is ``W_f feature + (W_d dir_enc + b)``);
- 2-D contiguous activations and in-place ReLUs (fewer large allocations; within timing noise on
  2 CPU cores). Fusing the density head into the feature layer measured no faster (slicing its
  output costs copies forward and zero-filled gradients backward), so the layout stays NeRF's.
The step is matmul-bound (about 70% of CPU time in mm/addmm for the paper config).

Mixed precision: the MLPs may run under ``torch.autocast`` (bf16 measured 2.2x to 2.7x faster per CPU
step on an AVX512-BF16 machine); sampling and volume rendering always run in the rays' dtype with autocast off.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from dofnerf.api import Backbone, Rays, RenderOutput, SceneInfo
from dofnerf.backbones.nerf.config import NERF_DEFAULTS
from dofnerf.errors import ConfigError
from dofnerf.ops.encoding import encoding_dim, positional_encoding
from dofnerf.ops.sampling import midpoints, sample_pdf, stratified_t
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


class NeRFField(nn.Module):
    """One NeRF MLP: encoded xyz (R, S, Dx) and encoded direction (R, Dd) -> raw density, rgb.

    ``forward`` returns ``(raw_density (R, S), rgb (R, S, 3))`` with rgb already through the sigmoid.
    Without view directions the last layer maps straight to (1 + 3) outputs (NeRF's output_linear).
    """

    def __init__(self, xyz_dim: int, dir_dim: int, depth: int, width: int, skip: int, use_viewdirs: bool):
        super().__init__()
        self.skip = skip
        self.use_viewdirs = use_viewdirs
        layers = []
        in_dim = xyz_dim
        for i in range(depth):
            layers.append(nn.Linear(in_dim, width))
            in_dim = width + xyz_dim if i == skip else width
        self.layers = nn.ModuleList(layers)
        if use_viewdirs:
            self.density = nn.Linear(in_dim, 1)
            self.feature = nn.Linear(in_dim, width)
            self.color_feature = nn.Linear(width, width // 2, bias=False)  # W_f
            self.color_dir = nn.Linear(dir_dim, width // 2)  # W_d and the colour layer's bias
            self.rgb = nn.Linear(width // 2, 3)
        else:
            self.output = nn.Linear(in_dim, 4)

    def direction_term(self, dir_enc: Tensor) -> Tensor | None:
        """Per-ray part of the colour layer's pre-activation: (R, Dd) -> (R, width / 2)."""
        return self.color_dir(dir_enc) if self.use_viewdirs else None

    def forward(self, xyz_enc: Tensor, dir_term: Tensor | None) -> tuple[Tensor, Tensor]:
        r, s, _ = xyz_enc.shape
        x = xyz_enc.reshape(r * s, -1)  # 2-D throughout: contiguous matmuls, no reshape copies
        h = x
        for i, layer in enumerate(self.layers):
            h = layer(h).relu_()  # in place: the linear's backward does not need its output
            if i == self.skip:
                h = torch.cat([x, h], dim=-1)
        if not self.use_viewdirs:
            out = self.output(h).reshape(r, s, 4)
            return out[..., 0], torch.sigmoid(out[..., 1:])
        raw_density = self.density(h).reshape(r, s)
        v = self.color_feature(self.feature(h)).reshape(r, s, -1) + dir_term[:, None, :]
        return raw_density, torch.sigmoid(self.rgb(v.relu_()))


@dataclass
class _Pass:
    rgb: Tensor  # (N, 3)
    disparity: Tensor  # (N,)
    acc: Tensor  # (N,)
    weights: Tensor  # (N, S)
    t: Tensor  # (N, S)


class NeRFBackbone(Backbone):
    """The paper's NeRF (see the module docstring); every constructor argument is config.

    Args:
        scene_info: added by the framework; NDC or metric rays and the scene's bounds.
        depth, width, skip: MLP layers, units per layer, the (0-based) layer after whose output the
            encoded xyz is re-concatenated; a skip outside 0 .. depth - 1 means no skip connection.
        xyz_freqs, dir_freqs: positional-encoding frequencies for positions and view directions.
        n_coarse, n_fine: samples per ray for the coarse network and the extra hierarchical samples
            for the fine network (which sees n_coarse + n_fine). ``n_fine = 0``: coarse network only.
        density_activation: a key of ``dofnerf.ops.volume.DENSITY_ACTIVATIONS``.
        raw_noise_std: std of Gaussian noise added to the raw density when training (NeRF's
            regulariser; 1.0, as in NeRF's and DoF-NeRF's LLFF configs; 0 turns it off).
        use_viewdirs: view-dependent colour.
        lindisp: coarse samples linear in inverse depth (not for NDC rays, whose t is linear in 1/z).
        perturb: stratified jitter of the coarse samples and random fine samples when training.
        chunk: the most samples per MLP call (bounded memory for large batches).
    """

    def __init__(
        self,
        scene_info: SceneInfo,
        depth: int = NERF_DEFAULTS.depth,
        width: int = NERF_DEFAULTS.width,
        skip: int = NERF_DEFAULTS.skip,
        xyz_freqs: int = NERF_DEFAULTS.xyz_freqs,
        dir_freqs: int = NERF_DEFAULTS.dir_freqs,
        n_coarse: int = NERF_DEFAULTS.n_coarse,
        n_fine: int = NERF_DEFAULTS.n_fine,
        density_activation: str = NERF_DEFAULTS.density_activation,
        raw_noise_std: float = NERF_DEFAULTS.raw_noise_std,
        use_viewdirs: bool = NERF_DEFAULTS.use_viewdirs,
        lindisp: bool = NERF_DEFAULTS.lindisp,
        perturb: bool = NERF_DEFAULTS.perturb,
        chunk: int = NERF_DEFAULTS.chunk,
    ):
        super().__init__()
        _check_config(
            depth=depth, width=width, skip=skip, xyz_freqs=xyz_freqs, dir_freqs=dir_freqs,
            n_coarse=n_coarse, n_fine=n_fine, density_activation=density_activation,
            raw_noise_std=raw_noise_std, chunk=chunk,
        )
        self.scene_info = scene_info
        self.xyz_freqs = int(xyz_freqs)
        self.dir_freqs = int(dir_freqs)
        self.n_coarse = int(n_coarse)
        self.n_fine = int(n_fine)
        self.density_activation = density_activation
        self.raw_noise_std = float(raw_noise_std)
        self.use_viewdirs = bool(use_viewdirs)
        self.lindisp = bool(lindisp)
        self.perturb = bool(perturb)
        self.chunk = int(chunk)
        xyz_dim = encoding_dim(3, self.xyz_freqs, True)
        dir_dim = encoding_dim(3, self.dir_freqs, True)
        make = lambda: NeRFField(xyz_dim, dir_dim, depth, width, skip, self.use_viewdirs)  # noqa: E731
        self.coarse = make()
        self.fine = make() if self.n_fine > 0 else None

    # -- contract -----------------------------------------------------------------------------

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        return {"field": [p for p in self.parameters() if p.requires_grad]}

    @property
    def field_evals_per_ray(self) -> int:
        """MLP evaluations per ray: n_coarse (coarse) + n_coarse + n_fine (fine), 192 for 64 + 64."""
        return self.n_coarse + (self.n_coarse + self.n_fine if self.n_fine > 0 else 0)

    def forward(self, rays: Rays, *, training: bool = False) -> RenderOutput:
        jitter = training and self.perturb
        t_coarse = stratified_t(rays.near, rays.far, self.n_coarse, perturb=jitter, lindisp=self.lindisp)
        dir_enc = positional_encoding(rays.viewdirs, self.dir_freqs) if self.use_viewdirs else None
        coarse = self._render(self.coarse, rays, t_coarse, dir_enc, training)
        stats = {"field_evals_per_ray": float(self.field_evals_per_ray)}
        if self.fine is None:
            return RenderOutput(
                rgb=coarse.rgb, disparity=coarse.disparity, acc=coarse.acc,
                extras={"weights": coarse.weights, "t_samples": coarse.t}, stats=stats,
            )
        with torch.no_grad():
            t_extra = sample_pdf(
                midpoints(t_coarse), coarse.weights[:, 1:-1].detach(), self.n_fine, deterministic=not jitter
            )
            t_fine = torch.sort(torch.cat([t_coarse.detach(), t_extra], dim=-1), dim=-1).values
        fine = self._render(self.fine, rays, t_fine, dir_enc, training)
        return RenderOutput(
            rgb=fine.rgb,
            disparity=fine.disparity,
            acc=fine.acc,
            extras={
                "coarse_rgb": coarse.rgb,
                "coarse_disparity": coarse.disparity,
                "coarse_acc": coarse.acc,
                "coarse_weights": coarse.weights,
                "coarse_t": coarse.t,
                "weights": fine.weights,
                "t_samples": fine.t,
            },
            stats=stats,
        )

    # -- internals ----------------------------------------------------------------------------

    def _field(self, field: NeRFField, xyz_enc: Tensor, dir_enc: Tensor | None) -> tuple[Tensor, Tensor]:
        """Evaluate ``field`` on (N, S, Dx) encodings, at most ``chunk`` samples per call."""
        n, s = xyz_enc.shape[:2]
        dir_term = field.direction_term(dir_enc) if dir_enc is not None else None
        rays_per_call = max(1, self.chunk // s)
        if rays_per_call >= n:
            return field(xyz_enc, dir_term)
        densities, rgbs = [], []
        for i in range(0, n, rays_per_call):
            sl = slice(i, i + rays_per_call)
            d, c = field(xyz_enc[sl], dir_term[sl] if dir_term is not None else None)
            densities.append(d)
            rgbs.append(c)
        return torch.cat(densities), torch.cat(rgbs)

    def _render(self, field: NeRFField, rays: Rays, t: Tensor, dir_enc: Tensor | None, training: bool) -> _Pass:
        points = rays.origins[:, None, :] + t[..., None] * rays.directions[:, None, :]  # (N, S, 3)
        xyz_enc = positional_encoding(points, self.xyz_freqs)
        raw_density, rgb = self._field(field, xyz_enc, dir_enc)
        # Volume rendering in the rays' precision even if the MLP ran under autocast (bf16 cumsums,
        # exps and the compositing einsum would lose the transmittance and the colour's low bits).
        with torch.autocast(device_type=t.device.type, enabled=False):
            raw_density, rgb = raw_density.to(t.dtype), rgb.to(t.dtype)
            if training and self.raw_noise_std > 0:
                raw_density = raw_density + torch.randn_like(raw_density) * self.raw_noise_std
            density = activate_density(raw_density, self.density_activation)
            dir_norm = torch.linalg.vector_norm(rays.directions, dim=-1)
            deltas = sample_deltas(t, rays.far, dir_norm)
            weights, _ = weights_from_alpha(alpha_from_density(density, deltas))
            t_hit = expected_t(weights, t, rays.far)
            return _Pass(
                rgb=composite(rgb, weights),
                disparity=self._disparity(rays, t_hit),
                acc=accumulation(weights),
                weights=weights,
                t=t,
            )

    @staticmethod
    def _disparity(rays: Rays, t_hit: Tensor) -> Tensor:
        """Inverse depth of the expected termination t (N,): :func:`dofnerf.ops.volume.ray_disparity`."""
        return ray_disparity(t_hit, ndc=rays.ndc, ndc_near=rays.ndc_near)


def _check_config(**cfg) -> None:
    def need(ok: bool, key: str, expected: str) -> None:
        if not ok:
            raise ConfigError(f"backbone.{key}={cfg[key]!r}: expected {expected}")

    for key in ("depth", "width", "n_coarse", "chunk"):
        need(isinstance(cfg[key], int) and cfg[key] >= 1, key, "a positive integer")
    for key in ("xyz_freqs", "dir_freqs", "n_fine"):
        need(isinstance(cfg[key], int) and cfg[key] >= 0, key, "a non-negative integer")
    need(isinstance(cfg["skip"], int), "skip", "an integer (outside 0 .. depth - 1: no skip connection)")
    need(cfg["width"] >= 2, "width", "at least 2 (the colour layer has width / 2 units)")
    need(cfg["density_activation"] in DENSITY_ACTIVATIONS, "density_activation",
         f"one of {sorted(DENSITY_ACTIVATIONS)}")
    need(cfg["raw_noise_std"] >= 0, "raw_noise_std", "a non-negative number")
    if cfg["n_fine"] > 0:
        need(cfg["n_coarse"] >= 3, "n_coarse", "at least 3 when n_fine > 0 (the fine PDF uses the inner coarse weights)")
