"""A meaningful score when the held-out views have no sharp reference (shallow-DoF photos).

The plain all-in-focus score compares a sharp render with a blurred photo: a method that sharpens
correctly scores worse than one that reproduces the blur. The refocused score instead blurs the
render with a lens fitted to that held-out photo, the field frozen (as deblurring papers evaluate on
blurry test views), and compares the result with the photo. Two numbers per view are fitted (the
aperture K and the focus disparity) by a grid search over the same candidates as the lens
initialisation (:func:`dofnerf.dof.init.grid_search_lens`), then a finer grid around the best.
The fit sees the held-out photo, so it is an upper bound of what a lens can explain; it is scored
beside the plain one, never instead of it.
"""

from __future__ import annotations

from typing import Mapping, Optional

import torch
from torch import Tensor

from dofnerf.dof.estimate import disparity_span, focus_candidates
from dofnerf.dof.init import grid_search_lens, refined_focus_candidates, refined_K_candidates
from dofnerf.ops.scatter import scatter_defocus
from dofnerf.runs.scores import LpipsScorer, mean_or_none, psnr, ssim

#: Gamma of the fitted scatter when the method has none (a NeRF baseline): the training default.
REFOCUS_GAMMA_DEFAULT = 2.0
#: The largest blur radius tried, as a fraction of the shorter image side.
REFOCUS_MAX_RADIUS_FRACTION = 0.08
#: K candidates of the coarse pass: 0 and this many - 1 doublings up to the largest radius.
REFOCUS_K_CANDIDATES = 10

NOTE = ("the held-out views are shallow-DoF photos with no sharp reference: metrics.psnr compares a sharp render "
        "with a blurred photo (a method that sharpens correctly scores lower); reference.refocused scores the render "
        "blurred by a lens fitted to each held-out photo (K and focus, the field frozen)")


def K_candidates(disparity: Tensor, count: int = REFOCUS_K_CANDIDATES) -> Tensor:
    """0 and ``count - 1`` doublings up to the K whose largest radius over the view's robust disparity
    range is REFOCUS_MAX_RADIUS_FRACTION of its shorter side. (count,) float32."""
    span = disparity_span([disparity])
    k_max = REFOCUS_MAX_RADIUS_FRACTION * min(disparity.shape[-2:]) / span
    return torch.cat([torch.zeros(1), k_max * torch.pow(2.0, -torch.arange(count - 1, dtype=torch.float32).flip(0))])


def fit_lens_to_photo(rgb: Tensor, disparity: Tensor, photo: Tensor, *, gamma: float) -> tuple[float, float, Tensor]:
    """The (K, focus disparity) whose scatter of the render best matches the photo (MSE), and that blur.

    Args:
        rgb: (H, W, 3) sharp render. disparity: (H, W) its disparity. photo: (H, W, 3) the held-out photo.
    Returns:
        K, focus disparity (the render's disparity units) and the blurred render (H, W, 3).
    """
    K_c, F_c = K_candidates(disparity), focus_candidates(disparity)
    K, focus, _ = grid_search_lens(rgb[None], disparity[None], photo[None], K_c, F_c, gamma=gamma)
    if K > 0:
        K, focus, _ = grid_search_lens(rgb[None], disparity[None], photo[None], refined_K_candidates(K),
                                       refined_focus_candidates(focus, F_c), gamma=gamma)
    if K <= 0:
        return 0.0, focus, rgb
    with torch.no_grad():
        blurred = scatter_defocus(rgb[None], (K * (disparity - focus))[None], gamma=gamma)[0]
    return K, focus, blurred.clamp(0, 1)


def refocused_scores(renders: Mapping[int, dict], photos: Mapping[int, Tensor], *, gamma: float,
                     lpips: Optional[LpipsScorer] = None) -> dict:
    """Per held-out view: the fitted lens and the scores of the refocused render against the photo.

    Args:
        renders: view index -> ``{"rgb": (H, W, 3), "disparity": (H, W)}``. photos: index -> (H, W, 3).
    Returns:
        ``{psnr, ssim, lpips, gamma, views: [{index, K, focus_disparity, psnr, ssim, lpips}]}`` (means over views).
    """
    views = []
    for index, image in renders.items():
        photo = photos[index].float()
        K, focus, blurred = fit_lens_to_photo(image["rgb"].float(), image["disparity"].float(), photo, gamma=gamma)
        views.append({"index": int(index), "K": K, "focus_disparity": focus, "psnr": psnr(blurred, photo),
                      "ssim": ssim(blurred, photo), "lpips": lpips(blurred, photo) if lpips is not None else None})
    return {
        "psnr": mean_or_none([v["psnr"] for v in views]),
        "ssim": mean_or_none([v["ssim"] for v in views]),
        "lpips": mean_or_none([v["lpips"] for v in views]),
        "gamma": float(gamma),
        "lens_units": "the render's disparity (working units)",
        "views": views,
    }


def refocus_gamma(cfg) -> float:
    """The scatter gamma of the fit: the method's (DoF-NeRF), else REFOCUS_GAMMA_DEFAULT."""
    method = cfg.get("method") or {}
    return float(method.get("gamma", REFOCUS_GAMMA_DEFAULT) if method.get("dof") else REFOCUS_GAMMA_DEFAULT)


def reference_block(scene, renders: Optional[Mapping[int, dict]], *, gamma: float,
                    lpips: Optional[LpipsScorer] = None, log=print) -> dict:
    """metrics.json ``reference``: what the held-out views were scored against and, when they have no
    sharp reference, the note (also logged) and the refocused scores (None when ``renders`` is None)."""
    reference = dict((scene.extras or {}).get("reference") or {"sharp": True, "source": "f11"})
    if reference.get("sharp", True):
        return reference
    reference["note"] = NOTE
    if log is not None:
        log("warning: " + NOTE)
    if renders is not None:
        photos = {i: scene.images[i] for i in renders}
        reference["refocused"] = refocused_scores(renders, photos, gamma=gamma, lpips=lpips)
    return reference
