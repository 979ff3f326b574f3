"""Load a finished (or interrupted) run: its config, its scene and its trained module."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import torch
from omegaconf import DictConfig, OmegaConf

from dofnerf.config import plain_config
from dofnerf.data.from_config import load_scene_from_config
from dofnerf.data.scene import scene_info_for
from dofnerf.dof.estimate import lens_groups
from dofnerf.errors import DofnerfError
from dofnerf.runs.folder import check_checkpoint
from dofnerf.train.module import DofNerfModule


def lens_group_of_image(cfg: DictConfig, scene) -> Optional[list[int]]:
    """The lens group of every image of ``scene`` under ``lens.groups``; None for a run without the DoF
    plug-in. Runs saved before the key existed used one K per image."""
    if not cfg.method.dof:
        return None
    return lens_groups(scene.kinds, str(cfg.lens.get("groups", "image")))[0]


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


def load_run(run_dir: str | Path, checkpoint: Optional[str | Path] = None, device: str = "cpu"):
    """(cfg, scene, module) of a run, the module's weights from its last checkpoint, in eval mode."""
    cfg = run_config(run_dir)
    scene = load_scene_from_config(cfg.data)
    path = Path(checkpoint) if checkpoint else best_checkpoint(run_dir)
    check_checkpoint(str(path))
    plain = plain_config(cfg, skip=("hydra", "run_name"))
    module = DofNerfModule(plain, scene_info_for(scene), scene.num_images,
                           lens_group_of_image=lens_group_of_image(cfg, scene))
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    missing, unexpected = module.load_state_dict(ckpt["state_dict"], strict=False)
    if unexpected or [m for m in missing if not m.endswith("lens_initialised")]:
        raise DofnerfError(f"{path}: checkpoint does not match the run's config (missing {missing[:3]}, unexpected {unexpected[:3]})")
    module.on_load_checkpoint(ckpt)
    module.apply_averaged_weights()  # train.ema_decay: evaluate and render the averaged parameters
    module.to(device).eval()
    return cfg, scene, module
