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


#: How the lens search places its evidence patches (``lens.init_placement``): ``grid`` (a fixed grid over
#: every image, :func:`probe_anchors`) or ``depth`` (where the field's disparity varies most,
#: :func:`depth_anchors`).
PLACEMENTS = ("grid", "depth")
#: ``depth`` placement: stride (pixels) of the coarse disparity render the patches are chosen on, and of
#: the candidate patch corners.
PLACEMENT_STRIDE_PX = 4
#: ``depth`` placement: two chosen patches overlap by at most this fraction of a patch's side along
#: either axis (so a depth edge is not probed by several near-copies of one patch).
PLACEMENT_MAX_OVERLAP = 0.5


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


def depth_anchors(coarse_disparity: Tensor, stride: int, height: int, width: int, patch: int,
                  count: int) -> list[tuple[int, int]]:
    """About ``count`` patch corners where the disparity varies most: the blur a lens gives differs most
    between depths, so such patches tell K and the focus apart, and a small object in front of a flat
    background is probed wherever it is (a fixed grid can miss it).

    Candidates are the corners on a ``stride`` grid inside the image; each scores the range (max - min)
    of ``coarse_disparity`` over its patch. Corners are taken one at a time: the best-scoring one that
    overlaps every taken one by at most :data:`PLACEMENT_MAX_OVERLAP` of the side along one axis, and
    among equal scores (a flat region) the one farthest from those taken, so a flat image gets patches
    spread over it. Where no candidate is left, the :func:`probe_anchors` grid fills up.

    Args:
        coarse_disparity: (h, w) disparity rendered at every ``stride``-th pixel (pixel (y s, x s)).
        stride: pixels between coarse samples; height, width: the image; patch: patch side (pixels).
    Returns:
        corners (y, x), in the order taken.
    """
    count = max(1, int(count))
    span = max(1, -(-patch // stride))  # coarse samples along a patch side
    d = coarse_disparity.float()[None, None]
    if d.shape[-2] < span or d.shape[-1] < span:
        return probe_anchors(height, width, patch, count)
    # range of every span x span window of the coarse map, window (i, j) = the patch at (i s, j s)
    ranges = (torch.nn.functional.max_pool2d(d, span, stride=1) + torch.nn.functional.max_pool2d(-d, span, stride=1))[0, 0]
    rows = min(ranges.shape[0], (height - patch) // stride + 1)
    cols = min(ranges.shape[1], (width - patch) // stride + 1)
    ys, xs = torch.meshgrid(torch.arange(rows) * stride, torch.arange(cols) * stride, indexing="ij")
    corners = torch.stack([ys.flatten(), xs.flatten()], dim=1)  # (n, 2) pixels
    scores = ranges[:rows, :cols].flatten()
    free = torch.ones(scores.numel(), dtype=torch.bool)
    nearest = torch.full((scores.numel(),), float("inf"))  # Chebyshev distance to the nearest taken corner
    limit = patch - PLACEMENT_MAX_OVERLAP * patch
    chosen: list[tuple[int, int]] = []
    while len(chosen) < count and bool(free.any()):
        best = scores[free].max()
        ties = free & (scores == best)
        pick = int(torch.where(ties, nearest, torch.full_like(nearest, -1.0)).argmax())
        y, x = int(corners[pick, 0]), int(corners[pick, 1])
        chosen.append((y, x))
        offsets = (corners - corners[pick]).abs()
        free &= (offsets[:, 0] >= limit) | (offsets[:, 1] >= limit)
        nearest = torch.minimum(nearest, offsets.max(dim=1).values.float())
    for corner in probe_anchors(height, width, patch, count):
        if len(chosen) >= count:
            break
        if corner not in chosen:
            chosen.append(corner)
    return chosen


def _coarse_disparity(module, scene, index: int, stride: int, chunk: int) -> Tensor:
    """(ceil(H / stride), ceil(W / stride)) disparity of training image ``index`` rendered at every
    ``stride``-th pixel (the backbone's own disparity; only its variation is used)."""
    rays = image_rays(scene, index)
    rows = torch.arange(0, scene.height, stride)
    cols = torch.arange(0, scene.width, stride)
    sel = (rows[:, None] * scene.width + cols[None, :]).flatten()
    out = module.backbone.render_rays_inference(rays[sel].to(module.device), chunk=chunk)
    return out.disparity.float().cpu().reshape(rows.numel(), cols.numel())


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
                  images: Optional[list[int]] = None, placement: str = "grid") -> dict[int, ImageEvidence]:
    """Training image index -> :class:`~dofnerf.dof.estimate.ImageEvidence`: ``patches`` patches of
    ``patch_size`` px over each training image (or each of ``images``), rendered by ``module.backbone``
    (evaluation mode), with their disparity in the lens model's units and the observed patches.
    ``placement``: ``grid`` (the same grid on every image, :func:`probe_anchors`) or ``depth`` (per
    image, where a coarse render's disparity varies most, :func:`depth_anchors`)."""
    if placement not in PLACEMENTS:
        raise ValueError(f"placement must be one of {', '.join(PLACEMENTS)}, got {placement!r}")
    units = module.cfg.method.units
    chunk = int(module.cfg.eval.chunk_rays)
    P = patch_size
    grid = probe_anchors(scene.height, scene.width, P, count=patches)
    was_training = module.backbone.training
    module.backbone.eval()
    evidence = {}
    for index in (scene.train_ids.tolist() if images is None else images):
        anchors = grid
        if placement == "depth":
            coarse = _coarse_disparity(module, scene, int(index), PLACEMENT_STRIDE_PX, chunk)
            anchors = depth_anchors(coarse, PLACEMENT_STRIDE_PX, scene.height, scene.width, P, patches)
        sel = torch.cat([(torch.arange(y, y + P)[:, None] * scene.width + torch.arange(x, x + P)[None, :]).flatten()
                         for y, x in anchors])
        M = len(anchors)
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
        evidence = lens_evidence(module, scene, P, int(lens_cfg.init_patches), images=searched,
                                 placement=str(lens_cfg.init_placement))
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
