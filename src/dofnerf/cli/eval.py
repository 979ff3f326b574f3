"""``dofnerf-eval run_dir=<run>``: re-score a finished run's test views all-in-focus and rewrite the
scores in its metrics.json (:func:`dofnerf.runs.evaluate.evaluate_run`; the other fields are kept)."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from dofnerf.cli._common import prepare_hydra, run_hydra_app, user_errors_exit
from dofnerf.runs.evaluate import evaluate_run
from dofnerf.runs.machine import pick_device


@hydra.main(config_path="../conf", config_name="eval", version_base="1.3")
@user_errors_exit
def _app(cfg: DictConfig) -> None:
    record = evaluate_run(
        str(cfg.run_dir), checkpoint=cfg.checkpoint, lpips_net=cfg.lpips_net, device=pick_device(str(cfg.device))
    )
    m = record.metrics
    lpips = "n/a" if m.lpips is None else f"{m.lpips:.4f}"
    print(f"{cfg.run_dir}: PSNR {m.psnr:.3f}  SSIM {m.ssim:.4f}  LPIPS {lpips}  ({len(record.views)} views)")


def main() -> None:
    prepare_hydra()
    run_hydra_app(_app)


if __name__ == "__main__":
    main()
