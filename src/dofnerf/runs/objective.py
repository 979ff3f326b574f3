"""The training app's return value, for Hydra sweepers that optimise (Optuna): a run's all-in-focus PSNR,
or the mean over several scenes.

``search.scenes`` (a list of ``data.scene`` values, default null) makes one call train the configuration
on each of those scenes, one after another, each in its own run folder under the job's folder
(``<job folder>/<scene>``, with the usual identity checks, so a repeated trial reuses finished runs),
and return the mean PSNR: a hyper-parameter search then scores a configuration on a set of scenes
(for example the tuning seeds of the generalisation suite, ``sweep/search/lens.yaml``) rather than on
one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from omegaconf import DictConfig, OmegaConf, open_dict

from dofnerf.errors import ConfigError
from dofnerf.runs.run import train_run


def search_scenes(cfg: DictConfig) -> Optional[list[str]]:
    """The scenes of ``search.scenes``, or None when the key is absent or null."""
    scenes = OmegaConf.select(cfg, "search.scenes", default=None)
    if scenes is None:
        return None
    if not OmegaConf.is_list(scenes) or not len(scenes):
        raise ConfigError(f"search.scenes={scenes!r}: expected a non-empty list of scene names, or null")
    return [str(s) for s in scenes]


def scene_config(cfg: DictConfig, scene: str) -> DictConfig:
    """A copy of ``cfg`` that trains ``scene`` (``data.scene`` replaced, ``search`` cleared)."""
    copy = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
    with open_dict(copy):
        copy.data.scene = scene
        copy.search.scenes = None
    return copy


def train_objective(cfg: DictConfig, run_dir: Path) -> dict:
    """Train ``cfg`` (on each of ``search.scenes`` when set) and return ``{"psnr", "runs"}``: the
    all-in-focus PSNR (the mean over the scenes) and each run's metrics. ``run_dir``: the job's folder."""
    scenes = search_scenes(cfg)
    if scenes is None:
        metrics = train_run(cfg, run_dir)
        return {"psnr": (metrics.get("metrics") or {}).get("psnr"), "runs": [metrics]}
    runs = []
    for scene in scenes:
        print(f"search: scene {scene} ({len(runs) + 1} of {len(scenes)})", flush=True)
        runs.append(train_run(scene_config(cfg, scene), Path(run_dir) / scene))
    scores = [(m.get("metrics") or {}).get("psnr") for m in runs]
    known = [s for s in scores if s is not None]
    return {"psnr": sum(known) / len(known) if len(known) == len(scores) else None, "runs": runs}
