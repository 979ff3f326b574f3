"""The data-driven lens initialisation at the start of the joint phase (``lens.init=data``).

For every training image the backbone renders a few patches all-in-focus (sharp colour and disparity);
a grid search over (K, focus) (:mod:`dofnerf.dof.init`) picks the pair whose scatter of the sharp
render best explains the observed patches, with the in-focus preferences of ``lens.init_*``. The
found values are written into the lens parameters once; the module's ``lens_initialised`` flag (saved
in checkpoints) keeps a resumed run from searching again.
"""

from __future__ import annotations

import math
from typing import Optional

import torch
from torch import Tensor

from dofnerf.data.rays import image_rays
from dofnerf.dof.init import (
    candidate_grid,
    grid_search_lens,
    pair_max_radius,
    prefer_in_focus,
    refined_focus_candidates,
    refined_K_candidates,
)
from dofnerf.dof.units import lens_disparity


def probe_anchors(height: int, width: int, patch: int, count: int) -> list[tuple[int, int]]:
    """About ``count`` patch corners on a rows x cols grid spread evenly over the image, rows / cols
    following the image's aspect ratio (12 patches of 32 px tile a 128 x 96 image exactly); clamped
    inside the image, duplicates removed, row-major."""
    count = max(1, int(count))
    rows = max(1, min(count, int(round(math.sqrt(count * height / width)))))
    cols = max(1, int(math.ceil(count / rows)))
    ys = torch.linspace(0, height - patch, rows).round().long().tolist()
    xs = torch.linspace(0, width - patch, cols).round().long().tolist()
    return list(dict.fromkeys((y, x) for y in ys for x in xs))


@torch.no_grad()
def max_radius_px(lens, units: str, scene_info) -> Tensor:
    """(N,) largest |defocus radius| (pixels) each image's lens can give over the scene's
    disparity range (NDC: [0, 1 / ndc_near]; metric: [1 / far, 1 / near])."""
    if scene_info.ndc:
        lo, hi = 0.0, 1.0 / float(scene_info.ndc_near)
    else:
        lo, hi = 1.0 / float(scene_info.far), 1.0 / float(scene_info.near)  # the loaders reject bounds <= 0
    bounds = lens_disparity(torch.tensor([lo, hi]), units=units, ndc_near=float(scene_info.ndc_near))
    lens_pairs = torch.stack([lens.K().float().cpu(), lens.focus_disparity().float().cpu()], dim=1)
    return pair_max_radius(bounds, lens_pairs)


@torch.no_grad()
def search_lens(module) -> Optional[dict]:
    """Grid-search every training image's (K, focus) and write them into ``module.lens``.

    Returns the per-image report (``{index: {K, focus_disparity, mse, mse_sharp,
    best_blur_max_radius_px}}``), or None without a search (``lens.init`` other than ``data``).
    """
    cfg = module.cfg
    if cfg["lens"]["init"] != "data":
        return None
    scene = module.datamodule.scene
    P = int(cfg["train"]["patch_size"])
    P = min(P, scene.height, scene.width)
    gamma = float(cfg["method"]["gamma"])
    units = cfg["method"]["units"]
    chunk = int(cfg.get("eval", {}).get("chunk_rays", 8192))
    tolerance = float(cfg["lens"].get("init_in_focus_tolerance", 0.0))
    max_in_focus_radius = float(cfg["lens"].get("init_in_focus_max_radius_px", 0.0))
    refine = bool(cfg["lens"].get("init_refine", False))
    probe_patches = int(cfg["lens"].get("init_patches", 4))
    report = {}
    found_K, found_focus, ids = [], [], []
    was_training = module.backbone.training
    module.backbone.eval()
    for index in scene.train_ids.tolist():
        rays = image_rays(scene, index)
        anchors = probe_anchors(scene.height, scene.width, P, count=probe_patches)
        sel = torch.cat(
            [
                (torch.arange(y, y + P)[:, None] * scene.width + torch.arange(x, x + P)[None, :]).flatten()
                for y, x in anchors
            ]
        )
        out = module.backbone.render_rays_chunked(rays[sel].to(module.device), chunk=chunk)
        M = len(anchors)
        sharp = out.rgb.reshape(M, P, P, 3).float().cpu()
        disparity = lens_disparity(out.disparity.float().cpu(), units=units, ndc_near=module.scene_info.ndc_near)
        disparity = disparity.reshape(M, P, P)
        observed = torch.stack([scene.images[index, y : y + P, x : x + P] for y, x in anchors]).float()
        # legacy units: the candidates are in legacy disparity units already (K / k_factor in set_values)
        K_c, F_c = candidate_grid(disparity, P)
        _, _, table = grid_search_lens(sharp, disparity, observed, K_c, F_c, gamma=gamma)
        sharp_mse = float(table[0].min())  # K_c[0] == 0: the unblurred field
        best_K, best_focus = prefer_in_focus(table, K_c, F_c, tolerance=tolerance)
        best_mse = float(table.min())
        if refine and best_K > 0:
            # second pass: a finer (K, focus) grid around the first pass's best
            K_fine = refined_K_candidates(best_K)
            F_fine = refined_focus_candidates(best_focus, F_c)
            best_K, best_focus, fine = grid_search_lens(sharp, disparity, observed, K_fine, F_fine, gamma=gamma)
            best_mse = float(fine.min())  # the chosen pair's MSE
        best_radius = float((best_K * (disparity - best_focus)).abs().max())
        if best_K > 0 and best_radius < max_in_focus_radius:
            best_K = 0.0  # a blur under a pixel smooths the field's noise; it is not defocus
        ids.append(index)
        found_K.append(best_K)
        found_focus.append(best_focus)
        report[int(index)] = {"K": best_K, "focus_disparity": best_focus, "mse": best_mse, "mse_sharp": sharp_mse,
                              "best_blur_max_radius_px": best_radius}
    module.backbone.train(was_training)
    index_t = torch.tensor(ids, device=module.lens.raw_K.device)
    module.lens.set_values(
        index_t,
        K=torch.tensor(found_K, device=index_t.device),
        focus_disparity=torch.tensor(found_focus, device=index_t.device),
    )
    in_focus = sum(1 for K in found_K if K == 0.0)
    blurred = sorted(K for K in found_K if K > 0.0)
    median = f"{blurred[len(blurred) // 2]:.3g}" if blurred else "-"
    print(f"lens init: {len(found_K)} training images searched; {in_focus} in focus (K = 0), "
          f"median K of the others {median} (working units)", flush=True)
    return report
