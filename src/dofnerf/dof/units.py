"""Units of the lens model: physical vs the released trainer's legacy units, and the dataset scale.

Two unit systems for the defocus radius ``S = K (d - d_F)``:

- ``physical`` (the default): ``d`` is the metric inverse depth the backbone renders, in working units
  (NDC: ``(1 - t) / ndc_near``), and K is in pixels per unit of that inverse depth;
- ``legacy``: the released trainer's, whose "disparity" is ``(1 / t_ndc) / 5`` and whose learned
  aperture is multiplied by 10.

Working units are the loader's rescaled scene units (``SceneData.scale`` working units per dataset
unit); learned and ground-truth lens values are reported in the dataset's own units:
``K_dataset = K_working / scale`` and ``disparity_dataset = disparity_working * scale``.
"""

from __future__ import annotations

from torch import Tensor

#: The unit systems of the lens model (``method.units``).
UNITS = ("physical", "legacy")
#: The released trainer multiplies its learned aperture by this factor ("legacy" units).
LEGACY_K_FACTOR = 10.0
#: The released trainer divides 1/t_ndc by this factor to get its "disparity" ("legacy" units).
LEGACY_DISPARITY_DIVISOR = 5.0
#: Smallest t_ndc that legacy_disparity divides by: guards 1/t at the near plane (t = 0).
LEGACY_MIN_T_NDC = 1e-3


def legacy_disparity(t_ndc: Tensor) -> Tensor:
    """The released trainer's depth unit: (1 / t_ndc) / 5, with t_ndc clamped at LEGACY_MIN_T_NDC. (N,) -> (N,)."""
    return 1.0 / t_ndc.clamp_min(LEGACY_MIN_T_NDC) / LEGACY_DISPARITY_DIVISOR


def legacy_lens_to_physical(K_legacy: float, focus_legacy: float, ndc_near: float = 1.0) -> tuple[float, float]:
    """The physical-units lens that blurs like a legacy-units lens near its focus.

    Legacy units (the released trainer): radius = K_l (g(d) - F_l) with g the legacy disparity of a
    physical NDC disparity d, g(d) = 1 / (5 (1 - d ndc_near)). The physical focus is the d where
    g(d) = F_l, and the physical K the slope of the legacy radius there (first order: equal blur next
    to the focus, so a frozen released constant blurs as much in physical units):

        t_F = 1 / (5 F_l),   d_F = (1 - t_F) / ndc_near,   K = K_l ndc_near / (5 t_F^2).

    ``K_legacy`` is the aperture after the trainer's x10 (e.g. 0.5 raw -> 5). Raises ValueError when the
    legacy focus lies outside the scene (t_F not in (0, 1]).
    """
    t_focus = 1.0 / (LEGACY_DISPARITY_DIVISOR * float(focus_legacy))
    if not 0.0 < t_focus <= 1.0:
        raise ValueError(f"legacy focus {focus_legacy} is outside the NDC scene (t = {t_focus:.3g})")
    return float(K_legacy) * ndc_near / (LEGACY_DISPARITY_DIVISOR * t_focus**2), (1.0 - t_focus) / ndc_near


def lens_disparity(disparity: Tensor, *, units: str, ndc_near: float = 1.0) -> Tensor:
    """The disparity the lens model works in: physical (unchanged) or the released code's legacy units.

    Args:
        disparity: (...) metric inverse depth, working units (NDC: (1 - t) / ndc_near).
        units: "physical" | "legacy".
    """
    if units == "physical":
        return disparity
    if units == "legacy":
        t_ndc = 1.0 - disparity * ndc_near
        return legacy_disparity(t_ndc)
    raise ValueError(f"units must be 'physical' or 'legacy', got {units!r}")


def k_factor_for_units(units: str) -> float:
    """Multiplier of the learned aperture: 1 (physical) or 10 (legacy, as the released trainer)."""
    return LEGACY_K_FACTOR if units == "legacy" else 1.0


def K_to_dataset(K: float, scale: float) -> float:
    """Aperture slope K (pixels per unit disparity) from working to dataset units: ``K / scale``."""
    return K / scale


def K_from_dataset(K: float, scale: float) -> float:
    """Aperture slope K from dataset to working units: ``K * scale``."""
    return K * scale


def disparity_to_dataset(disparity: float, scale: float) -> float:
    """An inverse depth (e.g. a focus disparity) from working to dataset units: ``disparity * scale``."""
    return disparity * scale


def disparity_from_dataset(disparity: float, scale: float) -> float:
    """An inverse depth from dataset to working units: ``disparity / scale``."""
    return disparity / scale


def disparity_from_dataset_distance(distance: float, scale: float) -> float:
    """A distance in dataset units (e.g. a focus distance) to a working-unit inverse depth: ``1 / (distance * scale)``."""
    return 1.0 / (distance * scale)
