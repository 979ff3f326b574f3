"""``dofnerf-eval run_dir=<run>``: re-score a finished run's test views all-in-focus and rewrite the
scores in its metrics.json (the other fields are kept; a run without metrics.json gets a new one)."""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

from dofnerf.cli._common import prepare_hydra, user_errors_exit


def pick_device(name: str) -> str:
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return name


def evaluate_run(run_dir: str, *, checkpoint=None, lpips_net=None, device: str = "cpu") -> dict:
    from dofnerf.io import atomic_write_json
    from dofnerf.lit.evaluate import evaluate_views
    from dofnerf.lit.load import load_run
    from dofnerf.lit.metrics import LpipsScorer
    from dofnerf.lit.run import METRICS_FILE, lens_report, score_summary

    cfg, scene, module = load_run(run_dir, checkpoint, device=device)
    net = lpips_net or str(cfg.eval.lpips_net)
    lpips = LpipsScorer(net, device=device)
    result = evaluate_views(
        module.backbone, scene, scene.test_ids.tolist(), chunk=int(cfg.eval.chunk_rays), lpips=lpips,
        device=device, keep_images=False,
    )
    path = Path(run_dir) / METRICS_FILE
    metrics = json.loads(path.read_text()) if path.is_file() else {"status": "evaluated"}
    metrics["metrics"] = score_summary(result, net, lpips)
    metrics["views"] = result["views"]
    metrics["render_seconds_per_image"] = result["render_seconds_per_image"]
    metrics["lens"] = lens_report(module, scene)
    atomic_write_json(path, metrics)
    return metrics


@hydra.main(config_path="../conf", config_name="eval", version_base="1.3")
@user_errors_exit
def _app(cfg: DictConfig) -> None:
    metrics = evaluate_run(
        str(cfg.run_dir), checkpoint=cfg.checkpoint, lpips_net=cfg.lpips_net, device=pick_device(str(cfg.device))
    )
    m = metrics["metrics"]
    lpips = "n/a" if m["lpips"] is None else f"{m['lpips']:.4f}"
    print(f"{cfg.run_dir}: PSNR {m['psnr']:.3f}  SSIM {m['ssim']:.4f}  LPIPS {lpips}  ({len(metrics['views'])} views)")


def main() -> None:
    prepare_hydra()
    _app()


if __name__ == "__main__":
    main()
