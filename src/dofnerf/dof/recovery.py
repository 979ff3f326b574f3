"""Lens recovery against ground truth: how well a run learned each image's aperture, focus and blur.

Per training image with a known lens (the built-in scenes write ``lens_truth.json`` and ``depth/``):

- ``K_rel_error`` = |K - K_true| / K_true (images with K_true > 0);
- ``focus_error_fraction`` = |d_F - d_F,true| / (the image's disparity range), where the disparity
  range is 1/z_min - 1/z_max over the image's true depth map (dataset units): the focus error as a
  fraction of the depths the image holds; only for images whose true blur is at least
  :data:`FOCUS_IDENTIFIABLE_RADIUS_PX` (the focus of an image without visible blur is not identifiable);
- ``true_max_radius_px`` = K_true max |1/z - d_F,true| over that range, the largest CoC radius the image
  really has; ``learned_max_radius_px`` the same with the learned lens (what the run blurs it by).

An image is *shallow* when its true largest radius exceeds :data:`SHALLOW_RADIUS_PX` and *all in focus*
when it is below :data:`ALL_IN_FOCUS_RADIUS_PX`. The in-focus decisions the summary counts:

- ``shallow_taken_in_focus``: shallow images whose learned largest radius is below
  :data:`ALL_IN_FOCUS_RADIUS_PX` (the run treats them as sharp);
- ``in_focus_given_blur``: all-in-focus images whose learned largest radius exceeds
  :data:`ALL_IN_FOCUS_RADIUS_PX` (the run blurs a sharp image, and the field learns to pre-sharpen).
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

SHALLOW_RADIUS_PX = 1.0
"""An image whose true largest CoC radius exceeds this (pixels) is shallow-DoF."""
ALL_IN_FOCUS_RADIUS_PX = 0.5
"""An image whose true largest CoC radius is below this (pixels) is all in focus; a learned lens
giving more than this blurs it."""
FOCUS_IDENTIFIABLE_RADIUS_PX = 1.0
"""Focus errors are reported for images whose true largest radius is at least this (pixels)."""
FOCUS_RANGE_MIN = 1e-9
"""Smallest disparity range a focus error is divided by (guards a flat depth map)."""


def radius_over_range(K: float, focus_disparity: Optional[float], disparity_lo: float, disparity_hi: float) -> float:
    """Largest |K (d - d_F)| for d in [lo, hi] (pixels); 0 when K is 0 or the focus is unknown."""
    if not K or focus_disparity is None:
        return 0.0
    return abs(K) * max(abs(disparity_hi - focus_disparity), abs(focus_disparity - disparity_lo))


def image_recovery(
    *, K: float, focus_disparity: float, K_true: Optional[float], focus_disparity_true: Optional[float],
    disparity_range: Optional[tuple[float, float]],
) -> dict[str, Any]:
    """The recovery entries of one image (dataset units; ``disparity_range`` = (1/z_max, 1/z_min))."""
    row: dict[str, Any] = {}
    if K_true:
        row["K_rel_error"] = abs(K - K_true) / abs(K_true)
    if focus_disparity_true is not None:
        row["focus_disparity_abs_error"] = abs(focus_disparity - focus_disparity_true)
    if disparity_range is None or K_true is None:
        return row
    lo, hi = disparity_range
    true_radius = radius_over_range(K_true, focus_disparity_true, lo, hi)
    row["true_max_radius_px"] = true_radius
    row["learned_max_radius_px"] = radius_over_range(K, focus_disparity, lo, hi)
    row["disparity_range"] = [lo, hi]
    if focus_disparity_true is not None and true_radius >= FOCUS_IDENTIFIABLE_RADIUS_PX:
        row["focus_error_fraction"] = abs(focus_disparity - focus_disparity_true) / max(hi - lo, FOCUS_RANGE_MIN)
    return row


def _median(values: Sequence[float]) -> Optional[float]:
    ordered = sorted(values)
    if not ordered:
        return None
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])


def recovery_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Medians and counts over the per-image rows (see the module docstring)."""
    K_err = [r["K_rel_error"] for r in rows if r.get("K_rel_error") is not None
             and r.get("true_max_radius_px", SHALLOW_RADIUS_PX + 1) > SHALLOW_RADIUS_PX]
    focus = [r["focus_error_fraction"] for r in rows if r.get("focus_error_fraction") is not None]
    shallow = [r for r in rows if r.get("true_max_radius_px") is not None and r["true_max_radius_px"] > SHALLOW_RADIUS_PX]
    sharp = [r for r in rows if r.get("true_max_radius_px") is not None and r["true_max_radius_px"] < ALL_IN_FOCUS_RADIUS_PX]
    return {
        "K_median_rel_error": _median(K_err),
        "K_mean_rel_error": sum(K_err) / len(K_err) if K_err else None,
        "focus_error_fraction_max": max(focus) if focus else None,
        "focus_error_fraction_median": _median(focus),
        "true_max_radius_px_max": max((r["true_max_radius_px"] for r in rows if r.get("true_max_radius_px") is not None),
                                      default=None),
        "K_rel_errors": [round(float(e), 6) for e in K_err],
        "shallow_images": len(shallow),
        "all_in_focus_images": len(sharp),
        "shallow_taken_in_focus": sum(1 for r in shallow if r["learned_max_radius_px"] < ALL_IN_FOCUS_RADIUS_PX),
        "in_focus_given_blur": sum(1 for r in sharp if r["learned_max_radius_px"] > ALL_IN_FOCUS_RADIUS_PX),
    }
