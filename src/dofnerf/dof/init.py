"""Data-driven lens initialisation (run once, at the start of the joint phase).

The radius |K (d - d_F)| is symmetric about d_F, so a focus on the wrong side of the scene explains a
blurred background almost as well; with every image initialised to the same constants about a third of
the background-focused images settle on a foreground-side focus (docs/method.md, "Lens
estimation"). Instead, for every training image, a grid search over (K, focus disparity) picks the
pair whose scatter of patches rendered by the pretrained field best explains the observed patches.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch
from torch import Tensor

from dofnerf.ops.scatter import scatter_defocus

#: Largest defocus radius (pixels) the K candidates reach over the rendered disparity range, as a
#: fraction of the patch side: a radius beyond a quarter of the patch is not identifiable from it.
MAX_RADIUS_FRACTION_OF_PATCH = 0.25
#: Smallest disparity range (working units) used to scale the K candidates; guards a division by a
#: zero range on a flat (single-depth) patch set.
MIN_DISPARITY_RANGE = 1e-3
#: Smallest focus-disparity candidate: a focus at infinity (disparity 0, e.g. empty background rays)
#: is moved to this, since the lens parametrisation (softplus) needs a positive value.
MIN_FOCUS_DISPARITY_CANDIDATE = 1e-4


def candidate_grid(
    disparity: Tensor, patch_size: int, *, num_K: int = 10, num_focus: int = 11
) -> tuple[Tensor, Tensor]:
    """Candidate K values (0 and a geometric ladder) and focus disparities (quantiles of ``disparity``).

    Args:
        disparity: (...) rendered disparities of one image's patches.
        patch_size: patch side in pixels.
    Returns:
        K candidates (num_K,) and focus-disparity candidates (num_focus,).
    """
    flat = disparity.detach().flatten().float()
    lo, hi = torch.quantile(flat, 0.01), torch.quantile(flat, 0.99)
    span = torch.clamp(hi - lo, min=MIN_DISPARITY_RANGE)
    k_max = MAX_RADIUS_FRACTION_OF_PATCH * patch_size / span
    ladder = k_max * torch.pow(2.0, -torch.arange(num_K - 1, dtype=torch.float32).flip(0))
    K = torch.cat([torch.zeros(1), ladder])
    focus = torch.quantile(flat, torch.linspace(0.0, 1.0, num_focus)).clamp_min(MIN_FOCUS_DISPARITY_CANDIDATE)
    return K, focus


def refined_K_candidates(best_K: float, *, octaves: float = 1.0, count: int = 9) -> Tensor:
    """A finer geometric ladder around ``best_K`` (from 2^-octaves/2 to 2^+octaves/2 times it), for a
    second search pass: the first pass's ladder doubles K from rung to rung. (count,) float32."""
    exponents = torch.linspace(-0.5 * octaves, 0.5 * octaves, count)
    return float(best_K) * torch.pow(2.0, exponents)


def refined_focus_candidates(best_focus: float, focus_candidates: Tensor, *, count: int = 9) -> Tensor:
    """A finer focus ladder between the coarse candidates next to ``best_focus`` (one coarse step
    beyond the grid when the best is at its edge: the first pass's quantiles are coarse where the
    scene's disparities are sparse). (count,) float32, each >= MIN_FOCUS_DISPARITY_CANDIDATE."""
    grid = torch.sort(focus_candidates.flatten().float()).values
    position = int(torch.argmin((grid - float(best_focus)).abs()))
    step_lo = grid[position] - grid[position - 1] if position > 0 else grid[min(position + 1, grid.numel() - 1)] - grid[position]
    step_hi = grid[position + 1] - grid[position] if position + 1 < grid.numel() else step_lo
    lo, hi = float(best_focus) - float(step_lo), float(best_focus) + float(step_hi)
    return torch.linspace(lo, hi, count).clamp_min(MIN_FOCUS_DISPARITY_CANDIDATE)


def prefer_in_focus(table: Tensor, K_candidates: Tensor, focus_candidates: Tensor, *, tolerance: float) -> tuple[float, float]:
    """The (K, focus) of ``table``'s minimum, except K = 0 when the unblurred field explains the patches
    within ``tolerance`` (relative MSE) of the best blur.

    A field that is still imperfect after the pretrain phase has noise that any blur smooths, so on
    all-in-focus images the plain minimum picks a small K > 0, which the joint phase then grows while
    the field learns to pre-sharpen (Table 5 setting). ``tolerance`` is ``lens.init_in_focus_tolerance``.

    Args:
        table: (A, B) MSE per (K, focus) candidate, as from :func:`grid_search_lens`.
        K_candidates: (A,), focus_candidates: (B,) as searched; K_candidates[k] == 0 marks the sharp row.
    Returns:
        (K, focus disparity).
    """
    flat = int(torch.argmin(table))
    best_K = float(K_candidates[flat // table.shape[1]])
    best_focus = float(focus_candidates[flat % table.shape[1]])
    zero_rows = (K_candidates == 0).nonzero().flatten()
    if best_K > 0 and zero_rows.numel() and tolerance > 0:
        sharp_mse = float(table[int(zero_rows[0])].min())
        if sharp_mse <= float(table.min()) * (1.0 + tolerance):
            return 0.0, best_focus
    return best_K, best_focus


def pair_max_radius(disparity: Tensor, pairs: Tensor) -> Tensor:
    """Largest defocus radius |K (d - d_F)| each candidate pair reaches over ``disparity``.

    Args:
        disparity: (...) rendered disparities.
        pairs: (N, 2) candidate (K, focus disparity) rows.
    Returns:
        (N,) radii in pixels (the radius is linear in d, so its maximum is at the extreme disparities).
    """
    d_min, d_max = disparity.min(), disparity.max()
    K, focus = pairs[:, 0], pairs[:, 1]
    return K.abs() * torch.maximum((d_max - focus).abs(), (focus - d_min).abs())


@dataclass
class FieldBlur:
    """The blur a field pretrained on every training image has at each pixel of one image's patches, as
    a squared CoC radius that depends on the candidate K of the image's own lens group:

        field_radius_sq(K) = K^2 own + other      (pixels^2, per pixel)

    A field fitted (least squares) to views of a point that see it with radii r_i is about the mean of
    those views, i.e. blurred by a kernel whose second moment is the mean of theirs; a disc's second
    moment grows as r^2, so the field's radius is about sqrt(mean_i r_i^2) (:func:`field_blur_of`).

    Attributes:
        own: (M, P, P) mean over all training images of (d - d_F,i)^2 for the images of this group, 0 for
            the others (disparity^2; multiplied by the group's K^2).
        other: (M, P, P) mean over all training images of K_i^2 (d - d_F,i)^2 for the other groups' images,
            0 for this group's (pixels^2).
    """

    own: Tensor
    other: Tensor


def field_blur_of(disparity: Tensor, focus_own: Tensor, lenses_other: Tensor, total_images: int) -> FieldBlur:
    """The :class:`FieldBlur` of one image's patches.

    Args:
        disparity: (M, P, P) the image's rendered disparity.
        focus_own: (n,) focus disparities of the images of the image's own group (itself included).
        lenses_other: (m, 2) (K, focus disparity) of the training images of the other groups.
        total_images: n + m, the training images the field was fitted to.
    Returns:
        :class:`FieldBlur` with (M, P, P) terms.
    """
    d = disparity.float()[None]
    own = ((d - focus_own.float().reshape(-1, 1, 1, 1)) ** 2).sum(dim=0) / total_images
    if lenses_other.numel():
        K, F = lenses_other[:, 0].float().reshape(-1, 1, 1, 1), lenses_other[:, 1].float().reshape(-1, 1, 1, 1)
        other = (K**2 * (d - F) ** 2).sum(dim=0) / total_images
    else:
        other = torch.zeros_like(own)
    return FieldBlur(own=own, other=other)


def residual_radius(disparity: Tensor, K: Tensor, focus: Tensor, field_blur: FieldBlur) -> Tensor:
    """The signed radius a scatter of the (already blurred) field needs to give a capture of radius
    K (d - d_F): sign(d - d_F) sqrt(max(K^2 (d - d_F)^2 - field_radius_sq(K), 0)) (squared radii of
    successive blurs add, to second order); 0 where the field is blurrier than the capture.

    Args:
        disparity: (M, P, P); K, focus: (c,) candidate pairs; field_blur: terms of shape (M, P, P).
    Returns:
        (c, M, P, P) signed radii in pixels.
    """
    K = K.float().reshape(-1, 1, 1, 1)
    offset = disparity.float()[None] - focus.float().reshape(-1, 1, 1, 1)
    squared = K**2 * (offset**2 - field_blur.own[None]) - field_blur.other[None]
    return torch.sign(offset) * torch.sqrt(squared.clamp_min(0.0))


def grid_search_lens(
    sharp: Tensor,
    disparity: Tensor,
    observed: Tensor,
    K_candidates: Tensor,
    focus_candidates: Tensor,
    *,
    gamma: float,
    chunk: int = 8,
    per_patch: bool = False,
    field_blur: Optional[FieldBlur] = None,
) -> tuple[float, float, Tensor]:
    """Best (K, focus disparity) for one image.

    The scatter's cost grows with the square of the largest radius in a call, so the candidate pairs
    are scattered in chunks of ``chunk`` pairs *in order of their largest radius*: a chunk of small
    blurs does not pay for the window of a large one (the table is the same as pair by pair; a test
    compares them).

    Args:
        sharp: (M, P, P, 3) patches rendered by the field (no scatter).
        disparity: (M, P, P) their rendered disparity.
        observed: (M, P, P, 3) the training image's patches at the same places.
        K_candidates: (A,), focus_candidates: (B,).
        gamma: scatter gamma.
        chunk: candidate pairs per scatter call.
        per_patch: return the table per patch, (A, B, M), instead of the mean over the patches.
        field_blur: the blur the field already has at every pixel (:class:`FieldBlur`): each candidate's
            radius becomes the one left to add (:func:`residual_radius`); None: the field is sharp.
    Returns:
        (best K, best focus disparity (of the mean over patches), (A, B) table of mean squared errors,
        or (A, B, M) with ``per_patch``).
    """
    M = sharp.shape[0]
    A, B = K_candidates.numel(), focus_candidates.numel()
    KK, FF = torch.meshgrid(K_candidates, focus_candidates, indexing="ij")
    pairs = torch.stack([KK.flatten(), FF.flatten()], dim=1)  # (A*B, 2)
    order = torch.argsort(pair_max_radius(disparity, pairs), stable=True)
    errors = torch.empty(A * B, M, dtype=torch.float64)
    with torch.no_grad():
        for start in range(0, A * B, chunk):
            rows = order[start : start + chunk]
            part = pairs[rows]  # (c, 2)
            c = part.shape[0]
            if field_blur is None:
                radius = part[:, 0, None, None, None] * (disparity[None] - part[:, 1, None, None, None])  # (c, M, P, P)
            else:
                radius = residual_radius(disparity, part[:, 0], part[:, 1], field_blur)
            blurred = scatter_defocus(
                sharp[None].expand(c, *sharp.shape).reshape(c * M, *sharp.shape[1:]),
                radius.reshape(c * M, *radius.shape[2:]),
                gamma=gamma,
            ).reshape(c, M, *sharp.shape[1:])
            errors[rows] = ((blurred - observed[None]) ** 2).mean(dim=(2, 3, 4)).double()
    table = errors.mean(dim=1).reshape(A, B)
    best = int(torch.argmin(table))
    if per_patch:
        return float(pairs[best, 0]), float(pairs[best, 1]), errors.reshape(A, B, M)
    return float(pairs[best, 0]), float(pairs[best, 1]), table
