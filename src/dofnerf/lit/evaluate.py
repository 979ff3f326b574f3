"""All-in-focus evaluation: render test views with the backbone alone (no scatter) and score them."""

from __future__ import annotations

import time
from typing import Optional, Sequence

import torch
from torch import Tensor

from dofnerf.api import Backbone, Rays
from dofnerf.lit.metrics import LpipsScorer, mean_or_none, psnr, ssim


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


@torch.no_grad()
def render_image(backbone: Backbone, rays: Rays, height: int, width: int, *, chunk: int = 8192) -> dict[str, Tensor]:
    """Render H*W row-major rays into images.

    Returns:
        rgb (H, W, 3), disparity (H, W), acc (H, W), all float32 on the CPU.
    """
    was_training = backbone.training
    backbone.eval()
    try:
        out = backbone.render_rays_chunked(rays, chunk=chunk)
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
    from dofnerf.data.rays import image_rays

    device = torch.device(device)
    views, images = [], {}
    for index in view_ids:
        index = int(index)
        rays = image_rays(scene, index).to(device)
        _sync(device)
        start = time.perf_counter()
        rendered = render_image(backbone, rays, scene.height, scene.width, chunk=chunk)
        _sync(device)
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
