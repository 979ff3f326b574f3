"""The scatter head: defocus radius from the rendered disparity, then Algorithm 1.

``S = K_i * (disparity - focus_disparity_i)`` (pixels, signed) for the patch of image i, then
``ops.scatter_defocus``. Applied to every supervised colour of the backbone (fine and coarse), always
with the *final* disparity, as the authors do for the coarse network.
"""

from __future__ import annotations

from typing import Mapping

import torch
from torch import Tensor

from dofnerf.dof.units import lens_disparity
from dofnerf.ops.optics import defocus_radius
from dofnerf.ops.scatter import scatter_defocus


class ScatterHead:
    """Blur the rendered patch(es) of one or more images with their lens.

    Args:
        gamma: gamma of Algorithm 1 (released trainer: 2).
        units: "physical" or "legacy" (see :func:`lens_disparity`).
        scatter_coarse: also scatter keys other than "rgb" (e.g. "coarse_rgb").
        in_focus_radius_px: a patch whose largest |S| is below this is returned unblurred (an image
            whose aperture collapsed to in-focus costs no scatter); while the lens needs a gradient the
            3x3 scatter still runs for its gradient only, so the lens can leave the in-focus zone.
        ndc_near: NDC near plane, for legacy units.
        depth_gradient: the radius keeps its gradient with respect to the rendered disparity (the field's
            geometry learns from the blur); False detaches the disparity (``method.depth_gradient``).
    """

    def __init__(
        self,
        *,
        gamma: float = 2.0,
        units: str = "physical",
        scatter_coarse: bool = True,
        in_focus_radius_px: float = 0.05,
        ndc_near: float = 1.0,
        blades: int | None = None,
        rotation: float = 0.0,
        depth_gradient: bool = True,
    ) -> None:
        self.gamma = float(gamma)
        self.units = units
        self.scatter_coarse = bool(scatter_coarse)
        self.in_focus_radius_px = float(in_focus_radius_px)
        self.ndc_near = float(ndc_near)
        self.blades = blades
        self.rotation = float(rotation)
        self.depth_gradient = bool(depth_gradient)
        lens_disparity(torch.zeros(1), units=units)  # validates units

    def radius(self, disparity: Tensor, K: Tensor, focus_disparity: Tensor) -> Tensor:
        """Signed defocus radius. disparity (B, H, W); K, focus_disparity (B,) -> (B, H, W) pixels."""
        d = lens_disparity(disparity, units=self.units, ndc_near=self.ndc_near)
        return defocus_radius(d, K, focus_disparity)

    def __call__(
        self, colours: Mapping[str, Tensor], disparity: Tensor, K: Tensor, focus_disparity: Tensor
    ) -> tuple[dict[str, Tensor], Tensor, bool]:
        """Scatter each colour.

        Args:
            colours: name -> (B, H, W, 3) rendered colours (e.g. "rgb", "coarse_rgb").
            disparity: (B, H, W) the final rendered disparity.
            K, focus_disparity: (B,) lens of each patch's image.
        Returns:
            (name -> (B, H, W, 3) blurred colours, the (B, H, W) radius used, whether scatter ran).
        """
        radius = self.radius(disparity if self.depth_gradient else disparity.detach(), K, focus_disparity)
        in_focus = float(radius.detach().abs().max()) < self.in_focus_radius_px
        if in_focus and not (torch.is_grad_enabled() and radius.requires_grad):
            return dict(colours), radius, False
        names = [n for n in colours if n == "rgb" or self.scatter_coarse]
        out = {n: colours[n] for n in colours if n not in names}
        # One call for all colours: the weights depend on the radius only (shared, since every colour is
        # scattered with the final disparity), so stacking along channels is exact and computes each
        # weight map once instead of once per colour.
        stacked = colours[names[0]] if len(names) == 1 else torch.cat([colours[n] for n in names], dim=-1)
        if in_focus:
            # In-focus skip with a live lens gradient: the forward value is the unblurred colour (as
            # when skipped), d/d(colour) the identity, and d/d(radius) that of the scatter at this
            # radius. Returning the colour alone would give K and the focus no gradient at all, so
            # an aperture driven below the threshold could never grow again (a dead lens, like the
            # released code's relu). The scatter at |S| < in_focus_radius_px is a 3x3 gather.
            blurred = scatter_defocus(stacked.detach(), radius, gamma=self.gamma, blades=self.blades,
                                      rotation=self.rotation)
            blurred = stacked + (blurred - blurred.detach())
        else:
            blurred = scatter_defocus(stacked, radius, gamma=self.gamma, blades=self.blades, rotation=self.rotation)
        if len(names) == 1:  # no copy and no slice node for the usual single colour
            out[names[0]] = blurred
        else:
            for i, name in enumerate(names):
                out[name] = blurred[..., 3 * i : 3 * i + 3]
        return out, radius, not in_focus
