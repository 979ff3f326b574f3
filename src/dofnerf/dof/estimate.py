"""Lens estimation from the pretrained field: one aperture per lens group, one focus per image.

At the start of the joint phase every training image's patches are rendered by the field (sharp, with
their disparity) and compared with the observed patches blurred by candidate lenses
(:func:`dofnerf.dof.init.grid_search_lens` gives one MSE table per image over (K, focus) candidates).

Images taken with the same aperture setting share one K (thin lens: K = f_px D / 2 depends on the
aperture and the focal length, not on the focus): a *lens group*. The group's K is the one that
explains all its images best, each with its own best focus:

    score_g(K) = sum_{i in g} min_F table_i(K, F) / min_F table_i(0, F)

(relative MSE, so every image counts alike whatever its texture). Pooling matters because the field
after pretraining is an average of sharp and blurred views: an image whose blurred region is small
(a background-focused photo with a small blurred foreground) is explained almost as well unblurred, so
its own table hardly tells its aperture, while images of the same group that are blurred over large
regions tell it clearly. The focus of each image is then the best one at the group's K, which is
well determined: with a large K a focus on the wrong side of the scene blurs the sharp region.

In focus: a group is taken as in focus (K = 0) when the blur it would give is under a pixel: the
median over its images of the largest radius K |d - d_F| over the probed disparities is below
``in_focus_max_radius_px``. A circle of confusion under a pixel is in focus in the ordinary sense,
and the best blur of a field that is only noisy (trained on sharp images) is that small, while a
shallow depth of field that matters is larger.

With one group per image (``lens.groups=image``) this is the paper's per-image parametrisation with a
data-driven start.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Mapping, Optional, Sequence

import torch
from torch import Tensor

from dofnerf.dof.init import (
    MAX_RADIUS_FRACTION_OF_PATCH,
    MIN_DISPARITY_RANGE,
    MIN_FOCUS_DISPARITY_CANDIDATE,
    FieldBlur,
    field_blur_of,
    grid_search_lens,
    refined_focus_candidates,
    refined_K_candidates,
)

#: How the field's own blur enters the search (``lens.init_field_blur``, :func:`estimate_lenses`).
FIELD_BLUR_MODES = ("none", "mean")
#: Corrected passes of ``field_blur=mean``.
FIELD_BLUR_PASSES = 2
#: How images are put into lens groups (``lens.groups``).
GROUP_MODES = ("auto", "aperture", "image", "all")
#: Aperture setting of each capture kind of the triplet layout: f4_obj and f4_bak are taken with the
#: same f-number (only the focus differs), f11 is the all-in-focus capture.
APERTURE_OF_KIND = {"f4_obj": "f4", "f4_bak": "f4", "f11": "f11"}
#: Quantiles of an image's rendered disparity that bound the radius it can get (robust to a few
#: stray disparities at occlusion edges and in empty space).
RADIUS_DISPARITY_QUANTILES = (0.01, 0.99)
#: K candidates of the coarse pass (0 and a ladder of doublings) and focus candidates per image.
NUM_K_CANDIDATES = 10
NUM_FOCUS_CANDIDATES = 11
#: Smallest MSE a relative score divides by: guards a perfectly explained image (MSE 0).
MIN_REFERENCE_MSE = 1e-12


def lens_groups(kinds: Sequence[str], mode: str) -> tuple[list[int], list[str]]:
    """Group index of every image and the group names.

    Args:
        kinds: per image, its capture kind (``f11``, ``f4_obj``, ``f4_bak``, or any other name).
        mode: ``aperture`` (one group per aperture setting: f4_obj and f4_bak together, f11 apart,
            any other kind its own), ``image`` (one group per image: the paper), ``all`` (one group),
            ``auto`` (``aperture`` when the kinds say the aperture, as the triplet layout does, else
            ``image``).
    Returns:
        (group index per image, group names).
    """
    if mode not in GROUP_MODES:
        raise ValueError(f"lens groups mode must be one of {', '.join(GROUP_MODES)}, got {mode!r}")
    if mode == "auto":
        mode = "aperture" if any(k in ("f4_obj", "f4_bak") for k in kinds) else "image"
    if mode == "image":
        return list(range(len(kinds))), [f"image{i}" for i in range(len(kinds))]
    if mode == "all":
        return [0] * len(kinds), ["all"]
    names: list[str] = []
    index = []
    for kind in kinds:
        name = APERTURE_OF_KIND.get(kind, kind)
        if name not in names:
            names.append(name)
        index.append(names.index(name))
    return index, names


#: How images are put into focus sets (``lens.focus_groups``): images of a set share one focus.
FOCUS_GROUP_MODES = ("auto", "setting", "image")
#: Capture kinds that name a focus setting (the triplet layout's shallow-DoF captures).
FOCUS_SETTING_KINDS = ("f4_obj", "f4_bak")


def focus_sets_of(kinds: Sequence[str], mode: str) -> list[int]:
    """Focus set index of every image.

    A lens keeps its focus distance until it is refocused, and the focus disparity is an inverse depth
    in the camera's frame, so the images taken with one focus setting share it. The triplet layout says
    which setting each capture is (``f4_obj`` focused on the object, ``f4_bak`` on the background).

    Args:
        kinds: per image, its capture kind.
        mode: ``setting`` (one set per capture kind), ``image`` (one per image: the paper), ``auto``
            (``setting`` when the kinds name the focus setting, as the triplet layout does, else
            ``image``).
    Returns:
        (len(kinds),) focus set index per image, numbered from 0 in order of first appearance.
    """
    if mode not in FOCUS_GROUP_MODES:
        raise ValueError(f"focus groups mode must be one of {', '.join(FOCUS_GROUP_MODES)}, got {mode!r}")
    if mode == "auto":
        mode = "setting" if any(k in FOCUS_SETTING_KINDS for k in kinds) else "image"
    if mode == "image":
        return list(range(len(kinds)))
    names: list[str] = []
    for kind in kinds:
        if kind not in names:
            names.append(kind)
    return [names.index(kind) for kind in kinds]


@dataclass
class ImageEvidence:
    """What the search sees of one image: rendered patches, their disparity and the observed patches.

    Attributes:
        sharp: (M, P, P, 3) patches rendered by the field (no scatter).
        disparity: (M, P, P) their disparity in the lens model's units.
        observed: (M, P, P, 3) the training image at the same places.
    """

    sharp: Tensor
    disparity: Tensor
    observed: Tensor
    field_blur: Optional[FieldBlur] = None
    """the blur the field already has at these pixels (``lens.init_field_blur=mean``); None: sharp"""


def _table(e: ImageEvidence, K_candidates: Tensor, focus_candidates: Tensor, *, gamma: float,
           per_patch: bool = False) -> tuple[float, float, Tensor]:
    """:func:`~dofnerf.dof.init.grid_search_lens` on one image's evidence (with its field blur)."""
    return grid_search_lens(e.sharp, e.disparity, e.observed, K_candidates, focus_candidates, gamma=gamma,
                            per_patch=per_patch, field_blur=e.field_blur)


@dataclass
class LensEstimate:
    """The estimate of one image: K (its group's), focus disparity, and the search's evidence."""

    K: float
    focus_disparity: float
    group: int
    mse: float                 # MSE of the chosen lens over the probed patches
    mse_sharp: float           # MSE of the unblurred field
    max_radius_px: float       # largest |radius| of the chosen lens over the image's probed disparities
    in_focus: bool             # the group was taken as in focus (K = 0)
    group_gain: float = 0.0    # the group's relative MSE gain of its best blur over no blur (coarse pass)
    group_radius_px: float = 0.0  # the group's median largest radius at its best blur (before the decision)


def disparity_span(disparities: Sequence[Tensor]) -> float:
    """Robust disparity range (1% .. 99% quantiles) of a set of images' rendered disparities, at least
    :data:`MIN_DISPARITY_RANGE`."""
    flat = torch.cat([d.detach().flatten().float() for d in disparities])
    lo, hi = torch.quantile(flat, RADIUS_DISPARITY_QUANTILES[0]), torch.quantile(flat, RADIUS_DISPARITY_QUANTILES[1])
    return max(float(hi - lo), MIN_DISPARITY_RANGE)


def K_ladder(span: float, patch_size: int, count: int = NUM_K_CANDIDATES) -> Tensor:
    """0 and ``count - 1`` doublings up to the K whose largest radius over ``span`` is
    MAX_RADIUS_FRACTION_OF_PATCH of the patch. (count,) float32."""
    k_max = MAX_RADIUS_FRACTION_OF_PATCH * patch_size / span
    ladder = k_max * torch.pow(2.0, -torch.arange(count - 1, dtype=torch.float32).flip(0))
    return torch.cat([torch.zeros(1), ladder])


def focus_candidates(disparity: Tensor, count: int = NUM_FOCUS_CANDIDATES) -> Tensor:
    """Quantiles of one image's rendered disparity (count,), each >= MIN_FOCUS_DISPARITY_CANDIDATE."""
    flat = disparity.detach().flatten().float()
    return torch.quantile(flat, torch.linspace(0.0, 1.0, count)).clamp_min(MIN_FOCUS_DISPARITY_CANDIDATE)


def max_radius(disparity: Tensor, K: float, focus_disparity: float) -> float:
    """Largest |K (d - d_F)| over the robust range of ``disparity`` (pixels)."""
    flat = disparity.detach().flatten().float()
    lo = float(torch.quantile(flat, RADIUS_DISPARITY_QUANTILES[0]))
    hi = float(torch.quantile(flat, RADIUS_DISPARITY_QUANTILES[1]))
    return abs(K) * max(abs(hi - focus_disparity), abs(focus_disparity - lo))


#: How an image's candidates are scored (``lens.init_score``).
SCORES = ("patch_log", "mse")


def image_scores(per_patch: Tensor, reference: Tensor, score: str) -> Tensor:
    """An image's score of every candidate, lower is better: (A, B) from its per-patch MSEs (A, B, M)
    and the unblurred per-patch MSEs (M,).

    ``mse``: the MSE over all patches relative to the unblurred one (a blur that helps a small region
    counts in proportion to its area). ``patch_log``: the mean over patches of log(MSE / unblurred MSE),
    i.e. the log of the geometric mean of the per-patch ratios: every patch counts alike, so a small
    blurred object improves its own patch's ratio as much as a blurred wall improves its patches'.
    """
    ref = reference.clamp_min(MIN_REFERENCE_MSE)
    if score == "mse":
        return per_patch.mean(dim=2) / ref.mean()
    if score == "patch_log":
        return torch.log(per_patch.clamp_min(MIN_REFERENCE_MSE) / ref).mean(dim=2)
    raise ValueError(f"score must be one of {', '.join(SCORES)}, got {score!r}")


def relative_gain_of(score_value: float, count: int, score: str) -> float:
    """The group's relative MSE improvement from its summed score over ``count`` images (0: none)."""
    mean = score_value / max(count, 1)
    return 1.0 - (mean if score == "mse" else float(torch.exp(torch.tensor(mean))))


#: How the group's K is searched (``lens.init_search``): ``full`` (every image, every rung of the K
#: ladder), ``climb`` (every image, the ladder climbed from 0 with an early stop) or ``fast`` (the climb
#: on a subset of the group's images); see :func:`estimate_lenses`.
SEARCHES = ("full", "climb", "fast")
#: ``fast`` search: images of a group that the K search uses (spread over the group); the others get
#: their focus at the found K.
FAST_SEARCH_IMAGES = 6
#: ``climb`` and ``fast`` searches: rungs of the K ladder past the best one, each scoring worse, after
#: which the ascending K search stops (the scatter's cost grows with the square of the radius, so the large
#: rungs are the expensive ones).
FAST_SEARCH_PATIENCE = 2


def spread_subset(images: Sequence[int], count: Optional[int]) -> list[int]:
    """``count`` of ``images`` evenly spread over the list (all of them when ``count`` is None or not
    smaller): in the alternate layout neighbours have different focus, so both kinds are kept."""
    images = list(images)
    if count is None or count >= len(images):
        return images
    step = len(images) / count
    return [images[int(i * step)] for i in range(count)]


def _rung_scores(evidence, images, K_rung: Tensor, F_c, reference, gamma: float, score: str):
    """Per image, (1, B, M) per-patch MSEs and (1, B) scores of one K rung (every focus candidate)."""
    tables, scores = {}, {}
    for i in images:
        e = evidence[i]
        _, _, tables[i] = _table(e, K_rung, F_c[i], gamma=gamma, per_patch=True)
        scores[i] = image_scores(tables[i], reference[i], score)
    return tables, scores


def _focus_sets(images: Sequence[int], focus_set_of: Mapping[int, int]) -> dict[int, list[int]]:
    """Focus set -> its images among ``images`` (in their order)."""
    sets: dict[int, list[int]] = {}
    for i in images:
        sets.setdefault(focus_set_of[i], []).append(i)
    return sets


def _pooled(scores: Mapping[int, Tensor], focus_set_of: Mapping[int, int]) -> dict[int, Tensor]:
    """Per focus set, the sum of its images' scores (each (..., B) over the set's focus candidates)."""
    pooled: dict[int, Tensor] = {}
    for i, value in scores.items():
        key = focus_set_of[i]
        pooled[key] = value if key not in pooled else pooled[key] + value
    return pooled


def _refine(evidence, images, K: float, focus: dict, F_c: dict, reference: dict, gamma: float, score: str,
            grid: bool, count: int, focus_set_of: Mapping[int, int]) -> tuple[float, dict, dict]:
    """The second pass: the group's K on a finer ladder around ``K`` and each focus set's focus on a
    finer ladder around its coarse best. Returns (K, focus per image, MSE per image).

    ``grid=False`` (the default): one axis at a time, K first (every image at its coarse focus), then
    each focus set's focus at the refined K: 9 + 9 scatters of the evidence per image. ``grid=True``:
    every (K, focus) pair of the two finer ladders, 9 x 9 per image (4.5 times the scatters; on the
    tuning seeds no better, docs/benchmarks.md "Lens estimation"). ``count``: the length of each finer
    ladder. ``F_c``: every image's coarse focus candidates (its focus set's); ``focus_set_of``: image ->
    focus set (images of a set share one focus)."""
    K_fine = refined_K_candidates(K, count=count)
    sets = _focus_sets(images, focus_set_of)
    F_fine = {key: refined_focus_candidates(focus[members[0]], F_c[members[0]], count=count)
              for key, members in sets.items()}
    if grid:
        fine = {}
        for i in images:
            e = evidence[i]
            _, _, table = _table(e, K_fine, F_fine[focus_set_of[i]], gamma=gamma, per_patch=True)
            fine[i] = (table, image_scores(table, reference[i], score))
        pooled = _pooled({i: fine[i][1] for i in images}, focus_set_of)
        row = int(torch.argmin(torch.stack([p.min(dim=1).values for p in pooled.values()]).sum(dim=0)))
        columns = {key: int(torch.argmin(p[row])) for key, p in pooled.items()}
        return (float(K_fine[row]), {i: float(F_fine[focus_set_of[i]][columns[focus_set_of[i]]]) for i in images},
                {i: float(fine[i][0][row, columns[focus_set_of[i]]].mean()) for i in images})
    by_K = []
    for i in images:
        e = evidence[i]
        _, _, table = _table(e, K_fine, torch.tensor([focus[i]]), gamma=gamma, per_patch=True)
        by_K.append(image_scores(table, reference[i], score)[:, 0])
    K = float(K_fine[int(torch.argmin(torch.stack(by_K).sum(dim=0)))])
    tables, scores = {}, {}
    for i in images:
        e = evidence[i]
        _, _, tables[i] = _table(e, torch.tensor([K]), F_fine[focus_set_of[i]], gamma=gamma, per_patch=True)
        scores[i] = image_scores(tables[i], reference[i], score)[0]
    columns = {key: int(torch.argmin(p)) for key, p in _pooled(scores, focus_set_of).items()}
    new_focus = {i: float(F_fine[focus_set_of[i]][columns[focus_set_of[i]]]) for i in images}
    new_mse = {i: float(tables[i][0, columns[focus_set_of[i]]].mean()) for i in images}
    return K, new_focus, new_mse


def estimate_lenses(
    evidence: Mapping[int, ImageEvidence],
    groups: Mapping[int, int],
    *,
    gamma: float,
    patch_size: int,
    in_focus_max_radius_px: float,
    in_focus_tolerance: float = 0.0,
    refine: bool = True,
    score: str = "patch_log",
    search: str = "climb",
    refine_grid: bool = False,
    refine_count: int = 9,
    field_blur: str = "none",
    field_blur_passes: int = FIELD_BLUR_PASSES,
    focus_sets: Optional[Mapping[int, int]] = None,
) -> dict[int, LensEstimate]:
    """K per lens group and focus per image (see the module docstring).

    Args:
        evidence: image index -> its patches (every training image: the field blur is a mean over them).
        groups: image index -> lens group index (images of a group share K).
        gamma: the scatter's gamma.
        patch_size: probed patch side (sets the K ladder's top).
        in_focus_max_radius_px: a group whose median largest radius is below this is in focus (K = 0);
            0 turns the rule off.
        in_focus_tolerance: also in focus when the best blur improves the group's relative MSE by
            less than this fraction (0: off).
        refine: a second pass on finer K and focus ladders around the first pass's best (:func:`_refine`).
        score: how candidates are compared (:func:`image_scores`): ``patch_log`` or ``mse``.
        search: ``full``: every image of the group scores every (K, focus) candidate. ``climb``: every
            image, but the K ladder is climbed from 0 and the climb stops :data:`FAST_SEARCH_PATIENCE`
            worse rungs past the best (the same result as ``full`` unless the group's score rises and
            falls again higher up the ladder). ``fast``: the climb on :data:`FAST_SEARCH_IMAGES` images
            of the group (:func:`spread_subset`); every other image then gets its focus (coarse, then
            refined) at the group's K.
        refine_grid: the second pass scores every pair of the finer ladders instead of one axis at a
            time (:func:`_refine`).
        refine_count: the length of each finer ladder of the second pass (9).
        field_blur: ``none``: the candidates scatter the field as if it were sharp. ``mean``: the field,
            fitted to all training images, is taken as blurred by their mean squared radius at every
            pixel (:class:`~dofnerf.dof.init.FieldBlur`), so a candidate scatters it by the radius
            left to add (:func:`~dofnerf.dof.init.residual_radius`); the in-focus decisions are those of
            a first, uncorrected pass, and ``field_blur_passes`` corrected passes follow, each with the
            field blur of the previous pass's lenses.
        field_blur_passes: corrected passes with ``field_blur=mean``.
        focus_sets: image index -> focus set: images of a set (within a lens group) share one focus,
            the one that explains them together best (:func:`focus_sets_of`); None: one focus per image.
    Returns:
        image index -> :class:`LensEstimate`.
    """
    if field_blur not in FIELD_BLUR_MODES:
        raise ValueError(f"field_blur must be one of {', '.join(FIELD_BLUR_MODES)}, got {field_blur!r}")
    options = dict(gamma=gamma, patch_size=patch_size, refine=refine, score=score, search=search,
                   refine_grid=refine_grid, refine_count=refine_count, focus_sets=focus_sets)
    out = _estimate_pass(evidence, groups, in_focus_max_radius_px=in_focus_max_radius_px,
                         in_focus_tolerance=in_focus_tolerance, **options)
    if field_blur == "none":
        return out
    for _ in range(int(field_blur_passes)):
        blurred = [i for i in out if not out[i].in_focus]
        if not blurred:
            break
        lenses_of = _group_lenses(groups, out)
        corrected = {i: replace(evidence[i], field_blur=field_blur_of(evidence[i].disparity, *lenses_of[groups[i]],
                                                                      total_images=len(out)))
                     for i in blurred}
        # the in-focus decision is the uncorrected pass's: the corrected passes only place the lenses
        out = {**out, **_estimate_pass(corrected, {i: groups[i] for i in corrected}, in_focus_max_radius_px=0.0,
                                       in_focus_tolerance=0.0, **options)}
    return out


def _group_lenses(groups: Mapping[int, int], lenses: Mapping[int, LensEstimate]) -> dict[int, tuple[Tensor, Tensor]]:
    """Per lens group, the arguments of :func:`~dofnerf.dof.init.field_blur_of` under the current
    ``lenses`` of every training image: (focus disparities of the group's images (n,), (K, focus
    disparity) of the other groups' images (m, 2))."""
    out = {}
    for group in set(groups[i] for i in lenses):
        own = [i for i in lenses if groups[i] == group]
        other = [i for i in lenses if groups[i] != group]
        out[group] = (torch.tensor([lenses[i].focus_disparity for i in own]),
                      torch.tensor([[lenses[i].K, lenses[i].focus_disparity] for i in other]).reshape(-1, 2))
    return out


def _estimate_pass(evidence: Mapping[int, ImageEvidence], groups: Mapping[int, int], *, gamma: float,
                   patch_size: int, in_focus_max_radius_px: float, in_focus_tolerance: float, refine: bool,
                   score: str, search: str, refine_grid: bool, refine_count: int,
                   focus_sets: Optional[Mapping[int, int]] = None) -> dict[int, LensEstimate]:
    """One search over every group of ``evidence`` (the arguments and defaults of :func:`estimate_lenses`)."""
    if search not in SEARCHES:
        raise ValueError(f"search must be one of {', '.join(SEARCHES)}, got {search!r}")
    fast = search == "fast"
    climb = search in ("climb", "fast")
    members: dict[int, list[int]] = {}
    for index in evidence:
        members.setdefault(int(groups[index]), []).append(int(index))
    out: dict[int, LensEstimate] = {}
    for group, images in sorted(members.items()):
        span = disparity_span([evidence[i].disparity for i in images])
        K_c = K_ladder(span, patch_size)
        # a focus set lies within the lens group: images that share a focus share an aperture too
        set_of = {i: (int(focus_sets[i]) if focus_sets is not None else i) for i in images}
        sets = _focus_sets(images, set_of)
        # the focus candidates of a set: quantiles of all its images' disparities
        F_set = {key: focus_candidates(torch.cat([evidence[i].disparity.flatten() for i in ims]))
                 for key, ims in sets.items()}
        F_c = {i: F_set[set_of[i]] for i in images}
        searched = spread_subset(images, FAST_SEARCH_IMAGES if fast else None)
        reference = {}
        for i in searched:  # K = 0 (rung 0): the unblurred field, the same for every focus
            e = evidence[i]
            _, _, table = _table(e, K_c[:1], F_c[i][:1], gamma=gamma, per_patch=True)
            reference[i] = table[0, 0]
        # rung 0's table is the reference for every focus candidate: not scored a second time
        per_patch = {i: [reference[i].expand(F_c[i].numel(), -1)] for i in searched}
        scores = {i: [image_scores(per_patch[i][0][None], reference[i], score)[0]] for i in searched}

        def rung_total(rung: int) -> float:
            """The group's score at a K rung: each focus set at its best focus for the rung."""
            pooled = _pooled({i: scores[i][rung] for i in searched}, set_of)
            return float(sum(p.min() for p in pooled.values()))

        totals, best_rung, worse = [rung_total(0)], 0, 0
        for rung in range(1, K_c.numel()):
            tables, rung_scores = _rung_scores(evidence, searched, K_c[rung : rung + 1], F_c, reference, gamma, score)
            for i in searched:
                per_patch[i].append(tables[i][0])
                scores[i].append(rung_scores[i][0])
            totals.append(rung_total(rung))
            if totals[-1] < totals[best_rung]:
                best_rung, worse = rung, 0
            elif rung > best_rung:
                worse += 1
                if climb and worse >= FAST_SEARCH_PATIENCE:
                    break
        relative_gain = relative_gain_of(totals[best_rung], len(searched), score)
        K = float(K_c[best_rung])
        columns = {key: int(torch.argmin(p)) for key, p in
                   _pooled({i: scores[i][best_rung] for i in searched}, set_of).items()}
        focus = {i: float(F_c[i][columns[set_of[i]]]) for i in searched}
        mse = {i: float(per_patch[i][best_rung][columns[set_of[i]]].mean()) for i in searched}
        if refine and K > 0:
            K, focus, mse = _refine(evidence, searched, K, focus, F_c, reference, gamma, score, refine_grid,
                                    refine_count, set_of)
        mse_sharp = {i: float(reference[i].mean()) for i in searched}
        rest = [i for i in images if i not in focus]
        for i in rest:
            e = evidence[i]
            _, _, sharp_table = _table(e, K_c[:1], F_c[i][:1], gamma=gamma, per_patch=True)
            mse_sharp[i] = float(sharp_table[0, 0].mean())
        for key, ims in _focus_sets(rest, set_of).items():
            # not in the K search: the focus at the group's K: a searched image's of the same focus set,
            # else the set's best over its coarse candidates, then a finer ladder
            known = [focus[j] for j in searched if set_of[j] == key]
            if K == 0.0:
                for i in ims:
                    focus[i], mse[i] = (known[0] if known else float(F_c[i][0])), mse_sharp[i]
                continue
            if known:
                for i in ims:
                    focus[i] = known[0]
                    mse[i] = float(_table(evidence[i], torch.tensor([K]), torch.tensor([known[0]]), gamma=gamma)[2][0, 0])
                continue
            ladder = F_set[key]
            for _ in range(2 if refine else 1):
                tables = {i: _table(evidence[i], torch.tensor([K]), ladder, gamma=gamma)[2][0] for i in ims}
                column = int(torch.argmin(sum(tables.values())))
                for i in ims:
                    focus[i], mse[i] = float(ladder[column]), float(tables[i][column])
                ladder = refined_focus_candidates(focus[ims[0]], F_set[key])
        radii = {i: max_radius(evidence[i].disparity, K, focus[i]) for i in images}
        median_radius = float(torch.tensor(sorted(radii.values())).median())
        in_focus = (K == 0.0 or (in_focus_max_radius_px > 0 and median_radius < in_focus_max_radius_px)
                    or (in_focus_tolerance > 0 and relative_gain < in_focus_tolerance))
        for i in images:
            out[i] = LensEstimate(
                K=0.0 if in_focus else K,
                focus_disparity=focus[i],
                group=group,
                mse=mse_sharp[i] if in_focus else mse[i],
                mse_sharp=mse_sharp[i],
                max_radius_px=0.0 if in_focus else radii[i],
                in_focus=in_focus,
                group_gain=relative_gain,
                group_radius_px=median_radius,
            )
    return out


def summarise(estimates: Mapping[int, LensEstimate], group_names: Optional[Sequence[str]] = None) -> str:
    """One line per group: its images, K (working units), whether in focus, median largest radius."""
    lines = []
    by_group: dict[int, list[LensEstimate]] = {}
    for e in estimates.values():
        by_group.setdefault(e.group, []).append(e)
    for group, items in sorted(by_group.items()):
        name = group_names[group] if group_names is not None and group < len(group_names) else f"group {group}"
        radii = sorted(e.max_radius_px for e in items)
        state = "in focus (K = 0)" if items[0].in_focus else f"K {items[0].K:.3g}, median largest radius {radii[len(radii) // 2]:.2f} px"
        lines.append(f"{name}: {len(items)} image(s), {state}")
    return "; ".join(lines)
