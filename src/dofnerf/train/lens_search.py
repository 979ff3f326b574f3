"""The lens initialisation at the start of the joint phase.

``lens.init=data``: for every training image the backbone renders a few patches all-in-focus (sharp
colour and disparity, :func:`lens_evidence`); :func:`dofnerf.dof.estimate.estimate_lenses` then finds
one K per lens group and a focus per image whose scatter of the sharp render best explains the observed
patches, with the in-focus rules of ``lens.init_*``. Images the data declares all-in-focus (the f11
capture of a triplet scene, or photos with ``data.photos_sharp=true``: :func:`declared_sharp`) start in
focus without a search (``lens.init_known_sharp``). ``lens.init=truth`` (an oracle for scenes with
ground truth) writes the true lenses. The values are written into the lens parameters once; the
module's ``lens_initialised`` flag (saved in checkpoints) keeps a resumed run from searching again.
"""

from __future__ import annotations

import math
from typing import Optional

import torch
from torch import Tensor

from dofnerf.config.schema import LensConfig
from dofnerf.data.rays import image_rays
from dofnerf.data.layout import known_sharp
from dofnerf.dof.estimate import ImageEvidence, LensEstimate, estimate_lenses, summarise
from dofnerf.dof.init import pair_max_radius
from dofnerf.dof.lens import released_constant_lens
from dofnerf.dof.units import lens_disparity
from dofnerf.errors import DofnerfError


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
def lens_evidence(module, scene, patch_size: int, patches: int,
                  images: Optional[list[int]] = None) -> dict[int, ImageEvidence]:
    """Training image index -> :class:`~dofnerf.dof.estimate.ImageEvidence`: ``patches`` patches of
    ``patch_size`` px on a grid over each training image (or each of ``images``), rendered by
    ``module.backbone`` (evaluation mode), with their disparity in the lens model's units and the
    observed patches."""
    units = module.cfg.method.units
    chunk = int(module.cfg.eval.chunk_rays)
    P = patch_size
    anchors = probe_anchors(scene.height, scene.width, P, count=patches)
    sel = torch.cat(
        [(torch.arange(y, y + P)[:, None] * scene.width + torch.arange(x, x + P)[None, :]).flatten() for y, x in anchors]
    )
    M = len(anchors)
    was_training = module.backbone.training
    module.backbone.eval()
    evidence = {}
    for index in (scene.train_ids.tolist() if images is None else images):
        rays = image_rays(scene, index)
        out = module.backbone.render_rays_inference(rays[sel].to(module.device), chunk=chunk)
        disparity = lens_disparity(out.disparity.float().cpu(), units=units, ndc_near=module.scene_info.ndc_near)
        evidence[int(index)] = ImageEvidence(
            sharp=out.rgb.reshape(M, P, P, 3).float().cpu(),
            disparity=disparity.reshape(M, P, P),
            observed=torch.stack([scene.images[index, y : y + P, x : x + P] for y, x in anchors]).float(),
        )
    module.backbone.train(was_training)
    return evidence


@torch.no_grad()
def search_lens(module) -> Optional[dict]:
    """Estimate K per lens group and focus per image from the pretrained field and write them into
    ``module.lens`` (``lens.init=data``); ``lens.init=truth`` writes the true lenses instead.

    Returns the per-image report (``{index: {K, focus_disparity, group, mse, mse_sharp,
    best_blur_max_radius_px, in_focus, group_gain, group_radius_px}}``), or None without a search
    (``lens.init=constant`` or ``truth``).
    """
    lens_cfg = module.cfg.lens
    if lens_cfg.init == "truth":
        lens_from_truth(module)
        return None
    if lens_cfg.init != "data":
        return None
    scene = module.datamodule.scene
    gamma = float(module.cfg.method.gamma)
    P = min(int(module.cfg.train.patch_size), scene.height, scene.width)
    train_ids = [int(i) for i in scene.train_ids.tolist()]
    groups = {i: int(module.lens.group_of_image[i]) for i in train_ids}
    focus_sets = {i: int(module.lens.focus_set_of_image[i]) for i in train_ids}
    sharp = declared_sharp(scene, groups) if bool(lens_cfg.init_known_sharp) else []
    sharp_set = set(sharp)
    searched = [i for i in train_ids if i not in sharp_set]
    estimates = {}
    if searched:
        evidence = lens_evidence(module, scene, P, int(lens_cfg.init_patches), images=searched)
        estimates = estimate_lenses(
            evidence, {i: groups[i] for i in searched}, gamma=gamma, patch_size=P,
            in_focus_max_radius_px=float(lens_cfg.init_in_focus_max_radius_px),
            in_focus_tolerance=float(lens_cfg.init_in_focus_tolerance),
            refine=bool(lens_cfg.init_refine),
            search=str(lens_cfg.init_search),
            field_blur=str(lens_cfg.init_field_blur),
            focus_sets={i: focus_sets[i] for i in searched},
        )
    if sharp:
        # declared all-in-focus by the data: in focus (K = 0, still learnable), no search; the focus
        # matters only once K grows, and starts at the constant one
        _, focus = initial_lens_values(lens_cfg, str(module.cfg.method.units), float(module.scene_info.ndc_near))
        for i in sharp:
            estimates[i] = LensEstimate(K=0.0, focus_disparity=focus, group=groups[i], mse=float("nan"),
                                        mse_sharp=float("nan"), max_radius_px=0.0, in_focus=True)
        print(f"lens init: {len(sharp)} training image(s) declared all-in-focus by the data (f11 captures, or "
              "data.photos_sharp=true) start in focus without a search (lens.init_known_sharp)", flush=True)
    ids = sorted(estimates)
    index_t = torch.tensor(ids, device=module.lens.raw_K.device)
    module.lens.set_values(
        index_t,
        # lens.init_K_scale: the start of the learned K relative to the estimate (see conf/lens/learn_both.yaml)
        K=torch.tensor([estimates[i].K * float(lens_cfg.init_K_scale) for i in ids], device=index_t.device),
        focus_disparity=torch.tensor([estimates[i].focus_disparity for i in ids], device=index_t.device),
        # Table 6's "fixed" rows: a frozen parameter is fixed at this estimate (lens.fixed_at=estimate)
        frozen_too=str(lens_cfg.fixed_at) == "estimate",
    )
    print(f"lens init: {len(searched)} of {len(ids)} training images searched; {summarise(estimates)} (working units)",
          flush=True)
    return {
        int(i): {"K": e.K, "focus_disparity": e.focus_disparity, "group": e.group, "mse": _finite(e.mse),
                 "mse_sharp": _finite(e.mse_sharp), "best_blur_max_radius_px": e.max_radius_px, "in_focus": e.in_focus,
                 "group_gain": e.group_gain, "group_radius_px": e.group_radius_px}
        for i, e in estimates.items()
    }


def _finite(value: float) -> Optional[float]:
    """``value``, or None where it is not finite (a declared-sharp image has no search MSE)."""
    return value if math.isfinite(value) else None


def declared_sharp(scene, groups: dict[int, int]) -> list[int]:
    """The training images the data declares all-in-focus (:func:`dofnerf.data.layout.known_sharp`)
    whose lens group holds only such images (an image's K is its group's, so a group that mixes them
    with other images is searched as a whole). Sorted indices."""
    extras = scene.extras or {}
    flags = known_sharp(scene.kinds, str(extras.get("layout", "llff")), dict(extras.get("reference", {})))
    candidates = {i for i in groups if flags[i]}
    mixed = {groups[i] for i in groups if not flags[i]}
    return sorted(i for i in candidates if groups[i] not in mixed)


@torch.no_grad()
def lens_from_truth(module) -> None:
    """lens.init=truth: every training image's true K and focus, in working units; frozen parameters are
    fixed at them too. DofnerfError without ground-truth lenses or in legacy units."""
    scene = module.datamodule.scene
    if scene.lens_truth is None or module.cfg.method.units != "physical":
        raise DofnerfError("lens.init=truth needs a scene with ground-truth lenses (lens_truth.json) and "
                           "method.units=physical")
    ids, K, focus = [], [], []
    for index in scene.train_ids.tolist():
        truth = scene.lens_truth[index]
        ids.append(index)
        K.append(float(truth.K_px_per_disparity or 0.0) * float(scene.scale))
        # an all-in-focus capture has no focus: any value does with K = 0
        focus.append(float(truth.focus_disparity) / float(scene.scale) if truth.focus_disparity else 0.5)
    index_t = torch.tensor(ids, device=module.lens.raw_K.device)
    module.lens.set_values(index_t, K=torch.tensor(K, device=index_t.device),
                           focus_disparity=torch.tensor(focus, device=index_t.device), frozen_too=True)
    print(f"lens init: ground truth of {len(ids)} training images (lens.init=truth)", flush=True)


def initial_lens_values(lens_cfg: LensConfig, units: str, ndc_near: float) -> tuple[float, float]:
    """(K, focus disparity) the lens starts from: ``lens.init_K`` / ``lens.init_focus_disparity``, where
    null the released trainer's constant in the method's units (:func:`~dofnerf.dof.lens.released_constant_lens`).
    ``lens.fixed_at=released`` makes a frozen parameter keep that constant (the data-driven estimate then
    sets the learnable ones only)."""
    released_K, released_focus = released_constant_lens(units, ndc_near)
    K = lens_cfg.init_K
    focus = lens_cfg.init_focus_disparity
    if str(lens_cfg.fixed_at) == "released":
        K = released_K if not lens_cfg.learn_aperture else K
        focus = released_focus if not lens_cfg.learn_focus else focus
    return (released_K if K is None else float(K)), (released_focus if focus is None else float(focus))
