"""The optimiser, assembled in one place: one Adam param group per backbone group, plus ``lens``.

Where each setting of a backbone group comes from, first match wins:

- learning rate: ``train.group_lr.<group>``, else the backbone's ``default_lrs()[<group>]``, else ``train.lr``;
- Adam betas / eps: ``train.adam_betas`` / ``train.adam_eps``, else the backbone's ``adam_defaults()``,
  else :data:`FRAMEWORK_ADAM`.

The ``lens`` group (the DoF plug-in's per-image K and focus) takes ``lens.lr`` and always the
framework's Adam settings. Rates change every step by :func:`set_learning_rates` (a pure function of
the global step, so a resumed run continues with the right rates).
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import torch

from dofnerf.api import Backbone
from dofnerf.config.schema import TrainConfig
from dofnerf.dof.lazy_adam import LazyAdam
from dofnerf.dof.lens import LensParams
from dofnerf.dof.schedule import field_base_lr, lr_at

#: Adam's settings where neither the backbone (``Backbone.adam_defaults``) nor the config says otherwise
#: (NeRF's; the lens group always uses them).
FRAMEWORK_ADAM: dict[str, Any] = {"betas": (0.9, 0.999), "eps": 1e-8}
#: The name of the lens parameters' group.
LENS_GROUP = "lens"


def backbone_adam_settings(backbone: Backbone, train: TrainConfig) -> dict[str, Any]:
    """Adam betas and eps of the backbone's groups: ``train.adam_betas`` / ``train.adam_eps`` where set,
    else the backbone's ``adam_defaults()``, else :data:`FRAMEWORK_ADAM`."""
    settings = {**FRAMEWORK_ADAM, **(getattr(backbone, "adam_defaults", dict)() or {})}
    if train.adam_betas is not None:
        settings["betas"] = train.adam_betas
    if train.adam_eps is not None:
        settings["eps"] = float(train.adam_eps)
    settings["betas"] = tuple(float(b) for b in settings["betas"])
    return settings


def fused_adam_supported(groups: list[dict]) -> bool:
    """Whether Adam's fused kernel (one pass over all parameters; same update as the per-tensor loop,
    about 2x cheaper on CPU for the grid backbone's many small tensors) applies: floating-point
    parameters on CPU or CUDA."""
    params = [p for g in groups for p in g["params"]]
    return bool(params) and all(p.device.type in ("cpu", "cuda") and p.is_floating_point() for p in params)


def param_groups(backbone: Backbone, lens: Optional[LensParams], train: TrainConfig, lens_lr: float) -> list[dict]:
    """Adam param groups (``params``, ``name``, ``base_lr``, ``lr`` and, for backbone groups, ``betas`` /
    ``eps``) by the rules of the module docstring; groups without a trainable parameter are left out."""
    default_lrs = getattr(backbone, "default_lrs", lambda: {})() or {}
    group_lr = dict(train.group_lr)
    groups = []
    for name, params in backbone.param_groups().items():
        params = [p for p in params if p.requires_grad]
        if params:
            lr = float(group_lr.get(name, default_lrs.get(name, train.lr)))
            groups.append({"params": params, "name": name, "base_lr": lr})
    if lens is not None:
        lens_params = lens.param_groups()[LENS_GROUP]
        if lens_params:
            groups.append({"params": lens_params, "name": LENS_GROUP, "base_lr": float(lens_lr)})
    backbone_adam = backbone_adam_settings(backbone, train)
    for g in groups:
        g["lr"] = g["base_lr"]
        if g["name"] != LENS_GROUP:
            g.update(backbone_adam)
    return groups


def build_optimizer(backbone: Backbone, lens: Optional[LensParams], train: TrainConfig, lens_lr: float, *,
                    lens_optimizer: str) -> torch.optim.Optimizer | list[torch.optim.Optimizer]:
    """Adam over :func:`param_groups` (fused where :func:`fused_adam_supported`). ``lens_optimizer=
    "lazy_adam"`` (``lens.optimizer``) gives the lens group its own :class:`~dofnerf.dof.lazy_adam.LazyAdam`
    (each image's entries move only on the steps that draw it): then a list ``[field Adam, lens LazyAdam]``;
    ``"adam"``: one Adam over all groups."""
    groups = param_groups(backbone, lens, train, lens_lr)
    lens_groups = [g for g in groups if g["name"] == LENS_GROUP]
    if lens_groups and lens_optimizer == "lazy_adam":
        field_groups = [g for g in groups if g["name"] != LENS_GROUP]
        return [torch.optim.Adam(field_groups, fused=fused_adam_supported(field_groups), **FRAMEWORK_ADAM),
                LazyAdam(lens_groups, **FRAMEWORK_ADAM)]
    return torch.optim.Adam(groups, fused=fused_adam_supported(groups), **FRAMEWORK_ADAM)


def set_learning_rates(optimizers: Sequence[torch.optim.Optimizer], step: int, train: TrainConfig, *,
                       dof: bool, patch_step: bool = True) -> dict[str, float]:
    """Set every group's rate for global ``step``; returns ``{group name: lr}``.

    Backbone groups: ``base_lr`` scaled by the step's field rate over ``train.lr`` (on a joint patch
    step, ``train.joint_lr`` ramped up over ``train.joint_warmup_steps``;
    :func:`dofnerf.dof.schedule.field_base_lr`) and decayed by :func:`dofnerf.dof.schedule.lr_at`; the lens
    group: its constant ``base_lr``. ``patch_step=False``: a joint step on random rays of the in-focus
    images, which keeps ``train.lr``.
    """
    pre = int(train.pretrain_steps)
    field_scale = field_base_lr(step, pre, lr=train.lr, joint_lr=train.joint_lr, dof=dof,
                                warmup_steps=int(train.joint_warmup_steps), patch_step=patch_step) / float(train.lr)
    lrs = {}
    for g in (g for optimizer in optimizers for g in optimizer.param_groups):
        if g["name"] == LENS_GROUP:
            g["lr"] = g["base_lr"]  # lens lr: constant
        else:
            g["lr"] = lr_at(
                step,
                base_lr=g["base_lr"] * field_scale,
                decay_steps=int(train.lr_decay_steps),
                decay_factor=float(train.lr_decay_factor),
            )
        lrs[g["name"]] = g["lr"]
    return lrs
