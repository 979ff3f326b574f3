"""``dofnerf-train``: train NeRF or DoF-NeRF on the configured scene (default: the built-in scene).

Examples::

    dofnerf-train                                  # DoF-NeRF, built-in 'cards' scene, profile=cpu
    dofnerf-train method=nerf profile=smoke        # the baseline, seconds
    dofnerf-train -m method=nerf,dof data.scene=cards,deep   # a sweep (Hydra multirun)
"""

from __future__ import annotations

import math
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from dofnerf.cli._common import prepare_hydra, run_hydra_app, user_errors_exit
from dofnerf.config import validate_train_config
from dofnerf.errors import DofnerfError


@hydra.main(config_path="../conf", config_name="train", version_base="1.3")
@user_errors_exit
def _app(cfg: DictConfig) -> float:
    """Train the configured run(s); returns the all-in-focus PSNR (the mean over ``search.scenes`` when
    set) so that Hydra sweepers can optimise it, NaN when there is none (a failed or stopped run).

    The trainer (torch, Lightning) is imported only once the config has passed its checks, so that
    an unknown option, a wrong type or a bad number is reported in about a second, not after the
    several seconds those imports take."""
    try:
        validate_train_config(cfg)
        from dofnerf.runs.folder import resolve_run_dir
        from dofnerf.runs.objective import train_objective

        result = train_objective(cfg, resolve_run_dir(cfg))
    except DofnerfError as exc:
        if not _is_multirun():
            raise
        from dofnerf.runs.folder import mark_failed

        # in a sweep one bad cell must not stop the others: record it, report it, go on
        path = mark_failed(cfg, str(exc))
        print(f"error: {exc} (cell marked failed: {path})", file=sys.stderr)
        return math.nan
    for metrics in result["runs"]:
        if metrics.get("status") != "finished":
            continue
        m = metrics["metrics"]
        lpips = "n/a" if m["lpips"] is None else f"{m['lpips']:.4f}"
        print(
            f"done: {metrics['identity']['method']} on {metrics['identity']['scene']}: "
            f"PSNR {m['psnr']:.3f}  SSIM {m['ssim']:.4f}  LPIPS {lpips}  -> {metrics['identity']['run_dir']}"
        )
    if len(result["runs"]) > 1 and result["psnr"] is not None:
        print(f"mean PSNR over {len(result['runs'])} scenes: {result['psnr']:.3f}")
    return math.nan if result["psnr"] is None else float(result["psnr"])


def _is_multirun() -> bool:
    try:
        return HydraConfig.get().mode == RunMode.MULTIRUN
    except ValueError:  # HydraConfig not set: not run by Hydra
        return False


def main() -> None:
    prepare_hydra()
    run_hydra_app(_app)


if __name__ == "__main__":
    main()
