"""Load a finished (or interrupted) run: its config, its scene and its trained module."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Optional

import torch
from omegaconf import DictConfig, OmegaConf

from dofnerf.config import ModuleConfig, module_config
from dofnerf.data.from_config import load_scene_from_config
from dofnerf.data.scene import scene_info_for
from dofnerf.dof.estimate import focus_sets_of, lens_groups
from dofnerf.errors import DofnerfError
from dofnerf.runs.folder import check_checkpoint
from dofnerf.train.module import DofNerfModule


def lens_group_of_image(cfg: ModuleConfig, scene) -> Optional[list[int]]:
    """The lens group of every image of ``scene`` under ``lens.groups``; None for a run without the DoF
    plug-in."""
    if not cfg.method.dof:
        return None
    return lens_groups(scene.kinds, str(cfg.lens.groups))[0]


def lens_focus_set_of_image(cfg: ModuleConfig, scene) -> Optional[list[int]]:
    """The focus set of every image of ``scene`` under ``lens.focus_groups``; None for a run without the
    DoF plug-in."""
    if not cfg.method.dof:
        return None
    return focus_sets_of(scene.kinds, str(cfg.lens.focus_groups))


def run_config(run_dir: str | Path) -> DictConfig:
    """The composed config of a run (``<run_dir>/.hydra/config.yaml``)."""
    path = Path(run_dir) / ".hydra" / "config.yaml"
    if not path.is_file():
        raise DofnerfError(f"{path}: not found; run_dir must be a dofnerf-train run folder")
    try:
        return OmegaConf.load(path)
    except Exception as exc:  # noqa: BLE001
        raise DofnerfError(f"{path}: unreadable config ({exc})") from None


def best_checkpoint(run_dir: str | Path) -> Path:
    """The run's ``checkpoints/last.ckpt``, else its latest ``step*.ckpt``; DofnerfError when there is none."""
    folder = Path(run_dir) / "checkpoints"
    last = folder / "last.ckpt"
    if last.is_file():
        return last
    found = sorted(folder.glob("step*.ckpt")) if folder.is_dir() else []
    if not found:
        raise DofnerfError(f"{folder}: no checkpoint found (train the run first)")
    return found[-1]


#: Backwards compatibility for run folders saved before a key existed (and only for them): the value
#: such a run was trained with, where the schema's default (what a new run gets) differs. Their
#: checkpoints hold parameters of that form: a softplus raw_K (``log`` would read it as another K), one
#: K per image (a group layout would change the lens parameters' shapes), plain Adam state, and a joint
#: phase on patches only. Keys a saved config lacks otherwise take the schema's default.
LEGACY_VALUES = {
    "lens.aperture_param": "softplus",
    "lens.focus_param": "softplus",
    "lens.groups": "image",
    "lens.optimizer": "adam",
    "method.in_focus_images_as_rays": False,
    "method.in_focus_patch_every": 0,
}


def saved_module_config(cfg: DictConfig) -> ModuleConfig:
    """The :class:`~dofnerf.config.schema.ModuleConfig` of a saved run's config: keys it lacks take
    :data:`LEGACY_VALUES` (for a run of the DoF plug-in), else the schema's defaults; keys the schema no
    longer knows are dropped."""
    cfg = copy.deepcopy(cfg)
    if bool(OmegaConf.select(cfg, "method.dof", default=False)):
        for dotted, value in LEGACY_VALUES.items():
            group, _, key = dotted.partition(".")
            if group in cfg and key not in cfg[group]:
                OmegaConf.update(cfg, dotted, value, force_add=True)
    return module_config(cfg, lenient=True)


def load_run(run_dir: str | Path, checkpoint: Optional[str | Path] = None, device: str = "cpu"):
    """(cfg, scene, module) of a run, the module's weights from its last checkpoint, in eval mode."""
    cfg = run_config(run_dir)
    scene = load_scene_from_config(cfg.data)
    path = Path(checkpoint) if checkpoint else best_checkpoint(run_dir)
    check_checkpoint(str(path))
    module_cfg = saved_module_config(cfg)
    module = DofNerfModule(module_cfg, scene_info_for(scene), scene.num_images,
                           lens_group_of_image=lens_group_of_image(module_cfg, scene),
                           lens_focus_set_of_image=lens_focus_set_of_image(module_cfg, scene))
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    missing, unexpected = module.load_state_dict(ckpt["state_dict"], strict=False)
    if unexpected or [m for m in missing if not m.endswith("lens_initialised")]:
        raise DofnerfError(f"{path}: checkpoint does not match the run's config (missing {missing[:3]}, unexpected {unexpected[:3]})")
    module.on_load_checkpoint(ckpt)
    module.apply_averaged_weights()  # train.ema_decay: evaluate and render the averaged parameters
    module.to(device).eval()
    return cfg, scene, module
