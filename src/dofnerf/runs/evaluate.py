"""All-in-focus evaluation: render test views with the backbone alone (no scatter) and score them;
the lens report (learned against true lens values); re-scoring a saved run (``dofnerf-eval``)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Optional, Sequence

import torch
from torch import Tensor

from dofnerf.api import Backbone, Rays
from dofnerf.data.layout import KIND_BACKGROUND, KIND_FOREGROUND
from dofnerf.data.rays import image_rays
from dofnerf.dof.recovery import image_recovery, recovery_summary
from dofnerf.dof.units import K_to_dataset, disparity_to_dataset
from dofnerf.runs.load import load_run
from dofnerf.runs.record import METRICS_FILE, MetricsRecord, Scores
from dofnerf.runs.refocus import reference_block, refocus_gamma
from dofnerf.runs.scores import LpipsScorer, mean_or_none, psnr, ssim
from dofnerf.train.timing import sync


@torch.no_grad()
def render_image(backbone: Backbone, rays: Rays, height: int, width: int, *, chunk: int = 8192) -> dict[str, Tensor]:
    """Render H*W row-major rays into images.

    Returns:
        rgb (H, W, 3), disparity (H, W), acc (H, W), all float32 on the CPU.
    """
    was_training = backbone.training
    backbone.eval()
    try:
        out = backbone.render_rays_inference(rays, chunk=chunk)
    finally:
        backbone.train(was_training)
    return {
        "rgb": out.rgb.reshape(height, width, 3).float().cpu(),
        "disparity": out.disparity.reshape(height, width).float().cpu(),
        "acc": out.acc.reshape(height, width).float().cpu(),
    }


def evaluate_views(
    backbone: Backbone,
    scene,
    view_ids: Sequence[int],
    *,
    chunk: int = 8192,
    lpips: Optional[LpipsScorer] = None,
    device: torch.device | str = "cpu",
    keep_images: bool = True,
) -> dict:
    """Render ``view_ids`` all-in-focus and score them against the scene's targets.

    The target of a test view is ``scene.images[i]`` (its all-in-focus image).

    Returns:
        dict with ``views`` (per-view dicts: index, psnr, ssim, lpips, render_seconds), means
        ``psnr``/``ssim``/``lpips`` (lpips None when unavailable), ``render_seconds_per_image`` and, if
        ``keep_images``, ``images`` (index -> rendered dict).
    """
    device = torch.device(device)
    views, images = [], {}
    for index in view_ids:
        index = int(index)
        rays = image_rays(scene, index).to(device)
        sync(device)
        start = time.perf_counter()
        rendered = render_image(backbone, rays, scene.height, scene.width, chunk=chunk)
        sync(device)
        seconds = time.perf_counter() - start
        target = scene.images[index].float()
        views.append(
            {
                "index": index,
                "psnr": psnr(rendered["rgb"], target),
                "ssim": ssim(rendered["rgb"], target),
                "lpips": lpips(rendered["rgb"], target) if lpips is not None else None,
                "render_seconds": seconds,
            }
        )
        if keep_images:
            images[index] = rendered
    result = {
        "views": views,
        "psnr": mean_or_none([v["psnr"] for v in views]),
        "ssim": mean_or_none([v["ssim"] for v in views]),
        "lpips": mean_or_none([v["lpips"] for v in views]),
        "render_seconds_per_image": mean_or_none([v["render_seconds"] for v in views]),
    }
    if keep_images:
        result["images"] = images
    return result


def score_summary(result: dict, lpips_net: str, lpips: LpipsScorer) -> Scores:
    """The ``metrics`` block of metrics.json from :func:`evaluate_views`' result (train and eval share it)."""
    return Scores(psnr=result["psnr"], ssim=result["ssim"], lpips=result["lpips"], lpips_net=lpips_net,
                  lpips_note=lpips.unavailable_reason)


def lens_report(module, scene) -> Optional[dict]:
    """Learned K and focus per training image in dataset units, with errors against ground truth."""
    if module.lens is None:
        return None

    K = module.lens.K().detach().cpu()
    focus = module.lens.focus_disparity().detach().cpu()
    scale = float(scene.scale)
    truth = scene.lens_truth
    units = module.cfg.method.units
    rows = []
    for index in scene.train_ids.tolist():
        row: dict[str, Any] = {
            "index": int(index),
            "kind": scene.kinds[index],
            "K": K_to_dataset(float(K[index]), scale) if units == "physical" else float(K[index]),
            "focus_disparity": (disparity_to_dataset(float(focus[index]), scale) if units == "physical"
                                else float(focus[index])),
            "units": "dataset" if units == "physical" else "legacy",
        }
        row["focus_distance"] = 1.0 / row["focus_disparity"] if row["focus_disparity"] > 0 else None
        if module.lens_init_report and int(index) in module.lens_init_report:
            row["group"] = module.lens_init_report[int(index)].get("group")
            row["init_in_focus"] = module.lens_init_report[int(index)].get("in_focus")
        if truth is not None and units == "physical":
            t = truth[index]
            row["K_true"] = t.K_px_per_disparity
            row["focus_disparity_true"] = t.focus_disparity
            row.update(image_recovery(K=row["K"], focus_disparity=row["focus_disparity"], K_true=t.K_px_per_disparity,
                                      focus_disparity_true=t.focus_disparity,
                                      disparity_range=true_disparity_range(scene, index)))
        rows.append(row)
    summary: dict[str, Any] = recovery_summary(rows) if truth is not None and units == "physical" else {}
    fg = [r["focus_disparity"] for r in rows if r["kind"] == KIND_FOREGROUND]
    bg = [r["focus_disparity"] for r in rows if r["kind"] == KIND_BACKGROUND]
    # foreground-focused images focus nearer: larger focus disparity than every background-focused one
    summary["focus_order_ok"] = (min(fg) > max(bg)) if fg and bg else None
    summary["scatter_steps"] = module.scatter_ran
    summary["scatter_skipped_in_focus"] = module.scatter_skipped
    summary["in_focus_ray_steps"] = module.in_focus_ray_steps
    return {"per_image": rows, "summary": summary, "init": module.lens_init_report}


def true_disparity_range(scene, index: int) -> Optional[tuple[float, float]]:
    """(1/z_max, 1/z_min) of image ``index``'s true depth map in dataset units, or None without one."""
    depth = (scene.extras or {}).get("depth")
    if depth is None:
        return None
    z = depth[index].double() / float(scene.scale)  # working -> dataset units
    z = z[torch.isfinite(z) & (z > 0)]
    if z.numel() == 0:
        return None
    return float(1.0 / z.max()), float(1.0 / z.min())


#: Rays per chunk when :func:`evaluate_stats` renders its view.
STATS_CHUNK_RAYS = 8192


def evaluate_stats(module, scene) -> dict:
    """Backbone stats (e.g. field evaluations per ray) over one test view's rays, evaluation mode."""
    index = int(scene.test_ids[0]) if len(scene.test_ids) else 0
    rays = image_rays(scene, index).to(module.device)
    with torch.no_grad():
        module.backbone.eval()
        out = module.backbone.render_rays_inference(rays, chunk=STATS_CHUNK_RAYS)
    return dict(out.stats)


def evaluate_run(run_dir: str | Path, *, checkpoint=None, lpips_net: Optional[str] = None,
                 device: str = "cpu") -> MetricsRecord:
    """Re-score a saved run's test views all-in-focus and rewrite the scores in its metrics.json (the
    other fields are kept; a run without metrics.json gets a new record, status ``evaluated``)."""
    cfg, scene, module = load_run(run_dir, checkpoint, device=device)
    net = lpips_net or str(cfg.eval.lpips_net)
    lpips = LpipsScorer(net, device=device)
    sharp = ((scene.extras or {}).get("reference") or {}).get("sharp", True)
    result = evaluate_views(
        module.backbone, scene, scene.test_ids.tolist(), chunk=int(cfg.eval.chunk_rays), lpips=lpips,
        device=device, keep_images=not sharp,
    )
    path = Path(run_dir) / METRICS_FILE
    record = MetricsRecord.read(path) if path.is_file() else MetricsRecord(status="evaluated")
    record.metrics = score_summary(result, net, lpips)
    record.views = result["views"]
    record.render_seconds_per_image = result["render_seconds_per_image"]
    record.lens = lens_report(module, scene)
    record.reference = reference_block(scene, result.get("images"), gamma=refocus_gamma(cfg), lpips=lpips)
    record.write(run_dir)
    return record
