"""``dofnerf-scene``: write a built-in benchmark scene, list the scenes, or run the synthetic protocol.

    dofnerf-scene name=cards out=./cards [width=128 height=96 views=24 seed=0 overwrite=true factor=2]
    dofnerf-scene list=true
    dofnerf-scene synthesize=/path/to/scene [blur_parameter=20 gamma=4 overwrite=true]

A user error prints one ``error: ...`` line on stderr and exits with status 2.
"""

from __future__ import annotations

import sys
import time

import hydra
from omegaconf import DictConfig

from dofnerf.cli._common import run_hydra_app, user_errors_exit
from dofnerf.data.scenes.catalog import list_scenes
from dofnerf.data.scenes.generate import generate_scene
from dofnerf.data.scenes.synthetic import synthesize_dof
from dofnerf.errors import ConfigError


def run(cfg: DictConfig) -> None:
    """Carry out one invocation (see the module docstring)."""
    if cfg.list:
        for name, description in list_scenes():
            print(f"{name:<11} {description}")
        return
    if cfg.synthesize:
        entries = synthesize_dof(str(cfg.synthesize), blur_parameter=float(cfg.blur_parameter), gamma=float(cfg.gamma),
                                 factor=cfg.factor, overwrite=bool(cfg.overwrite), write_truth=True)
        print(f"wrote {len(entries)} shallow-DoF images into {cfg.synthesize}/images/{{f4_bak,f4_obj}}")
        return
    if cfg.out in (None, ""):
        raise ConfigError("out is not set: give the folder to write the scene to (out=/path/to/folder)")
    start = time.perf_counter()
    out = generate_scene(
        str(cfg.name), str(cfg.out), width=cfg.width, height=cfg.height, num_views=cfg.views, seed=cfg.seed,
        lens_samples=cfg.lens_samples, aa_samples=cfg.aa_samples, overwrite=bool(cfg.overwrite),
        factor=cfg.factor, protocol=str(cfg.protocol),
    )
    print(f"wrote scene {cfg.name!s} ({cfg.width}x{cfg.height}, {cfg.views} views) to {out} "
          f"in {time.perf_counter() - start:.1f} s")


@hydra.main(config_path="../conf", config_name="scene", version_base="1.3")
@user_errors_exit
def _app(cfg: DictConfig) -> None:
    run(cfg)


def main() -> None:
    run_hydra_app(_app)


if __name__ == "__main__":
    sys.exit(main())
