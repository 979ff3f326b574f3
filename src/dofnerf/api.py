"""The small, stable surface that backbones and plugins use.

A *backbone* turns a batch of rays into a :class:`RenderOutput`. Anything that meets this contract gets
depth of field for free: the DoF plug-in (``dofnerf.dof``) consumes only ``rgb`` and ``disparity``
rendered over a patch.

Conventions (README.md, "Units"):

- colours are float32 in [0, 1], channels last;
- ``disparity`` is metric inverse depth 1/z (z the depth along the camera's viewing axis) in the
  *scene's working units* (after the loader's rescaling); for NDC scenes it is
  ``(1 - t_ndc) / ndc_near`` and needs no reciprocal of a rendered depth;
- rays are world-space; for NDC scenes ``origins``/``directions`` are already in NDC space and
  ``viewdirs`` are the unit world-space directions that the view-dependent branch sees.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Iterable, Mapping, Optional

import torch
from torch import Tensor, nn


@dataclass
class Rays:
    """A flat batch of N rays.

    Attributes:
        origins: (N, 3) ray origins (NDC space when ``ndc`` is true).
        directions: (N, 3) ray directions, not necessarily unit (NDC space when ``ndc``).
        viewdirs: (N, 3) unit world-space viewing directions.
        near: (N,) start of the ray interval in the ray parameter t.
        far: (N,) end of the ray interval in t.
        image_index: (N,) int64 global index of the image each ray belongs to.
        ndc: whether origins/directions are in NDC space (t in [0, 1] maps to z_ndc in [-1, 1]).
        ndc_near: the near plane (working units) that the NDC warp used; disparity = (1 - t) / ndc_near.
    """

    origins: Tensor
    directions: Tensor
    viewdirs: Tensor
    near: Tensor
    far: Tensor
    image_index: Tensor
    ndc: bool = True
    ndc_near: float = 1.0

    def __len__(self) -> int:
        return int(self.origins.shape[0])

    def _tensor_fields(self) -> list[str]:
        return [f.name for f in fields(self) if isinstance(getattr(self, f.name), Tensor)]

    def to(self, device: torch.device | str) -> "Rays":
        kwargs = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in self._tensor_fields():
            kwargs[name] = kwargs[name].to(device)
        return Rays(**kwargs)

    def __getitem__(self, index: slice | Tensor) -> "Rays":
        """Select a subset of rays (a slice, index tensor or boolean mask)."""
        kwargs = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in self._tensor_fields():
            kwargs[name] = kwargs[name][index]
        return Rays(**kwargs)

    @staticmethod
    def cat(parts: Iterable["Rays"]) -> "Rays":
        parts = list(parts)
        if not parts:
            raise ValueError("Rays.cat needs at least one batch")
        kwargs = {f.name: getattr(parts[0], f.name) for f in fields(parts[0])}
        for name in parts[0]._tensor_fields():
            kwargs[name] = torch.cat([getattr(p, name) for p in parts], dim=0)
        return Rays(**kwargs)


@dataclass
class RenderOutput:
    """What a backbone renders for N rays.

    Attributes:
        rgb: (N, 3) composited colour in [0, 1] (the final / fine estimate).
        disparity: (N,) concentrated inverse depth 1/H_c in working units (see module docstring).
        acc: (N,) accumulated opacity in [0, 1].
        extras: named auxiliary outputs. Keys ending in ``_rgb`` of shape (N, 3) (for example
            ``coarse_rgb``) are also photometrically supervised, and the DoF plug-in scatters them with
            the final disparity, as the authors do for the coarse network. Other keys (``weights``,
            ``t_samples``, per-sample values) are for the backbone's own extra losses and for logging.
        stats: scalar diagnostics (for example ``field_evals_per_ray``), plain floats.
    """

    rgb: Tensor
    disparity: Tensor
    acc: Tensor
    extras: dict[str, Tensor] = field(default_factory=dict)
    stats: dict[str, float] = field(default_factory=dict)

    def supervised_rgbs(self) -> dict[str, Tensor]:
        """All (name -> (N, 3)) colour estimates that the photometric loss supervises."""
        out = {"rgb": self.rgb}
        out.update({k: v for k, v in self.extras.items() if k.endswith("_rgb")})
        return out

    @staticmethod
    def cat(parts: Iterable["RenderOutput"]) -> "RenderOutput":
        parts = list(parts)
        keys = [k for k in parts[0].extras if parts[0].extras[k].dim() >= 1]
        stats: dict[str, float] = {}
        for name in parts[0].stats:
            stats[name] = float(sum(p.stats.get(name, 0.0) for p in parts) / len(parts))
        return RenderOutput(
            rgb=torch.cat([p.rgb for p in parts]),
            disparity=torch.cat([p.disparity for p in parts]),
            acc=torch.cat([p.acc for p in parts]),
            extras={k: torch.cat([p.extras[k] for p in parts]) for k in keys},
            stats=stats,
        )


class Backbone(nn.Module):
    """Base class of every backbone (built-in or plugin).

    Subclasses implement :meth:`forward`. They may override :meth:`param_groups` (default: one group
    "field" with every parameter), :meth:`extra_losses` (default: none), ``required_batch_keys``
    (batch entries besides rays and rgb that the backbone needs, for example ``"sparse_depth"``), and
    :meth:`on_train_step` (called with the global step before each optimisation step, for resolution
    schedules or occupancy-grid updates).

    Constructor keyword arguments come from the backbone's Hydra config; the framework adds
    ``scene_info`` (a :class:`SceneInfo`) so that a backbone can size itself to the scene.
    """

    #: batch keys besides ``rays`` and ``rgb`` that this backbone needs from the data layer.
    required_batch_keys: ClassVar[tuple[str, ...]] = ()

    def forward(self, rays: Rays, *, training: bool = False) -> RenderOutput:  # pragma: no cover
        raise NotImplementedError

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        """Parameter groups by name; each name may get its own learning rate in config."""
        return {"field": [p for p in self.parameters() if p.requires_grad]}

    def adam_defaults(self) -> dict[str, Any]:
        """Adam settings for this backbone's groups, ``{"betas": (b1, b2), "eps": e}`` or a subset;
        ``train.adam_betas`` / ``train.adam_eps`` override them and the framework's (0.9, 0.999) and
        1e-8 fill what is missing. The lens group always keeps the framework's settings."""
        return {}

    def extra_losses(
        self, output: RenderOutput, batch: Mapping[str, Any], *, step: int
    ) -> dict[str, Tensor]:
        """Backbone-specific loss terms (already weighted), for example DS-NeRF's depth loss."""
        return {}

    def on_train_step(self, step: int) -> Optional[bool]:
        """Hook called before each training step with the global step.

        Return True when the hook changed parameters outside the optimiser (the grid backbone's
        coarse-to-fine upsampling), so that parameter averages (``train.ema_decay``) restart from the
        new values; None or False otherwise."""

    @torch.no_grad()
    def render_rays_chunked(self, rays: Rays, chunk: int = 4096) -> RenderOutput:
        """Render many rays in evaluation mode, ``chunk`` rays at a time (bounded memory)."""
        parts = [self(rays[i : i + chunk], training=False) for i in range(0, len(rays), chunk)]
        return RenderOutput.cat(parts)

    def render_rays_inference(self, rays: Rays, chunk: int = 4096) -> RenderOutput:
        """rgb, disparity, acc and stats of :meth:`render_rays_chunked`, rendered under
        ``torch.inference_mode``: no autograd bookkeeping at all (for the grid backbone on CPU about a
        fifth cheaper per ray than under ``no_grad``), and no per-sample extras kept (a full image's
        sample weights are tens of MB). The returned tensors are copied out of inference mode, so callers
        may modify them or use them with autograd. The framework uses it for renders nobody
        differentiates (test views, the lens search's evidence) in the middle of training too, so a
        backbone must not keep a tensor it creates during a forward pass for later training steps (an
        inference tensor cannot be saved for backward); the contract's ``check_inference_render`` tests
        that a training step still works after one."""
        parts = []
        with torch.inference_mode():
            for i in range(0, len(rays), chunk):
                out = self(rays[i : i + chunk], training=False)
                parts.append(RenderOutput(rgb=out.rgb, disparity=out.disparity, acc=out.acc, stats=out.stats))
            out = RenderOutput.cat(parts)
        return RenderOutput(rgb=out.rgb.clone(), disparity=out.disparity.clone(), acc=out.acc.clone(),
                            stats=dict(out.stats))


@dataclass(frozen=True)
class SceneInfo:
    """What a backbone may know about the scene when it is built.

    Attributes:
        ndc: whether rays are in NDC space.
        near, far: bounds of the ray parameter t (0 and 1 in NDC).
        ndc_near: the NDC near plane in working units (disparity = (1 - t) / ndc_near).
        scene_bbox: (2, 3) axis-aligned box of the sampled region in ray space ([-1, 1]^3 in NDC).
        num_images: total number of images (train and test) for per-image parameters.
    """

    ndc: bool
    near: float
    far: float
    ndc_near: float
    scene_bbox: tuple[tuple[float, float, float], tuple[float, float, float]]
    num_images: int
