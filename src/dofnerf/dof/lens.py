"""Per-image lens parameters: aperture slope K_i and focus disparity 1/F_i.

Both are kept positive by a smooth parametrisation: unlike the released code's ``relu(x) + 1e-5``
neither can "die" at 0 (the gradient never vanishes exactly), and a parameter driven towards 0 stays
finite and recoverable.

- focus: softplus (raw -> log(1 + e^raw)), or the released code's ``relu(raw) + 1e-5``
  (``focus_param="relu"``, ``method=dof_paper``).
- aperture K: ``aperture_param="log"`` (default, K = e^raw), ``"softplus"``, or ``"relu"`` (the
  released code's, ``method=dof_paper``: a K driven below 0 has no gradient any more).
  K's scale is that of the scene (pixels per unit inverse depth: focal length x aperture / scene
  scale), tens on the built-in scenes, and each image's K gets a gradient only when one of its patches
  is drawn (every N-th joint step for N training images). Under softplus one Adam step moves K by about
  ``lens.lr`` in absolute terms, so a K that starts at 5 needs hundreds of its own steps to reach 18; in
  log space a step moves K by about ``lens.lr`` *relative* to its value, the same on any scene scale
  (docs/method.md, "Lens parametrisation"; figures in docs/benchmarks.md).

Units ("physical", the default): K in pixels of signed CoC radius per unit of working-unit inverse
depth, so that the defocus radius is ``S = K * (disparity - focus_disparity)`` with disparity the metric
inverse depth the backbone renders (thin lens: K = focal_px * aperture_diameter / 2). "legacy" reproduces
the released trainer: its disparity is ``(1 / t_ndc) / 5`` and its K is multiplied by 10
(see :mod:`dofnerf.dof.units`).

A frozen parameter (``learn_aperture=False`` / ``learn_focus=False``, the Table 6 ablations) is a buffer:
excluded from the optimiser and unchanged by training. It is fixed at the data-driven estimate of the
start of the joint phase (``lens.fixed_at=estimate``, the default) or at the released code's constant
(``lens.fixed_at=released``: raw 0.5 in its legacy units, converted to physical units by
:func:`legacy_lens_to_physical`; Table 6's rows ``cell/aperture_only`` / ``cell/focus_only`` set it, the
paper's initial value).

Lens groups: images taken with the same aperture share one K (``group_of_image``). Focus sets: images
taken with the same focus setting share one focus disparity (``focus_set_of_image``; by default each
image has its own, as in the paper). See :mod:`dofnerf.dof.estimate`.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from dofnerf.dof.units import LEGACY_K_FACTOR, legacy_lens_to_physical

#: Smallest value the inverse softplus is asked to invert (values below are clamped to it). Guards
#: log(expm1(0)) = -inf when a lens value is initialised at exactly 0 (K = 0: in focus).
SOFTPLUS_INVERSE_MIN = 1e-6

#: Smallest K stored by the log parametrisation (pixels per unit disparity): guards log(0) = -inf when
#: K is initialised at exactly 0 (an in-focus image). At disparities of order 1 the radius is then
#: 1e-4 px, far below ScatterHead's in-focus threshold (an exact in-focus skip), and K can still grow.
LOG_PARAM_MIN_K = 1e-4
#: The aperture parametrisations LensParams accepts.
APERTURE_PARAMS = ("log", "softplus", "relu")
#: The focus parametrisations LensParams accepts.
FOCUS_PARAMS = ("softplus", "relu")
#: The released code's positivity floor: K and focus are ``relu(raw) + RELU_FLOOR``. Keeps the value
#: positive; a raw value driven below 0 gets no gradient any more (the parameter "dies").
RELU_FLOOR = 1e-5
#: The released trainer's initial raw K and focus (``lens.init=constant`` with ``method=dof_paper``).
RELEASED_INIT_RAW = 0.5


def inverse_softplus(value: Tensor) -> Tensor:
    """raw such that softplus(raw) == value (value clamped to >= SOFTPLUS_INVERSE_MIN); same shape."""
    value = value.clamp_min(SOFTPLUS_INVERSE_MIN)
    # log(expm1(v)) computed stably: for large v it is v + log(1 - e^-v).
    return torch.where(value > 20.0, value + torch.log(-torch.expm1(-value)), torch.log(torch.expm1(value)))


def released_constant_lens(units: str, ndc_near: float = 1.0) -> tuple[float, float]:
    """(K, focus disparity) of the released trainer's constant initialisation (raw 0.5 for both, K x 10)
    in ``units``: (5, 0.5) in legacy units; :func:`legacy_lens_to_physical` of that in physical units."""
    K_legacy, focus_legacy = RELEASED_INIT_RAW * LEGACY_K_FACTOR, RELEASED_INIT_RAW
    if units == "legacy":
        return K_legacy, focus_legacy
    return legacy_lens_to_physical(K_legacy, focus_legacy, ndc_near)


class LensParams(nn.Module):
    """One aperture K_i and one focus disparity d_F,i per image (train and test views).

    Args:
        num_images: total number of images.
        init_K: initial K (scalar or (num_images,) tensor), >= 0.
        init_focus_disparity: initial focus disparity (scalar or (num_images,)), > 0.
        learn_aperture, learn_focus: whether each is a learnable parameter or a frozen buffer.
        k_factor: multiplies the parametrised K (1 in physical units, 10 in legacy units).
        aperture_param: "log" (K = k_factor e^raw), "softplus" (K = k_factor softplus(raw)) or "relu"
            (K = k_factor (relu(raw) + RELU_FLOOR), the released code's).
        focus_param: "softplus" (default) or "relu" (the released code's).
        group_of_image: optional (num_images,) lens group of every image: images of a group share one
            K (taken with the same aperture). None: one K per image (the paper).
        focus_set_of_image: optional (num_images,) focus set of every image: images of a set share one
            focus disparity (taken with the same focus setting). None: one focus per image (the paper).
    """

    def __init__(
        self,
        num_images: int,
        init_K: float | Tensor = 0.5,
        init_focus_disparity: float | Tensor = 0.5,
        *,
        learn_aperture: bool = True,
        learn_focus: bool = True,
        k_factor: float = 1.0,
        aperture_param: str = "log",
        group_of_image: Optional[Sequence[int]] = None,
        focus_param: str = "softplus",
        focus_set_of_image: Optional[Sequence[int]] = None,
    ) -> None:
        super().__init__()
        if num_images <= 0:
            raise ValueError(f"num_images must be positive, got {num_images}")
        if aperture_param not in APERTURE_PARAMS:
            raise ValueError(f"aperture_param must be one of {', '.join(APERTURE_PARAMS)}, got {aperture_param!r}")
        if focus_param not in FOCUS_PARAMS:
            raise ValueError(f"focus_param must be one of {', '.join(FOCUS_PARAMS)}, got {focus_param!r}")
        self.aperture_param = aperture_param
        self.focus_param = focus_param
        self.num_images = int(num_images)
        self.learn_aperture = bool(learn_aperture)
        self.learn_focus = bool(learn_focus)
        self.k_factor = float(k_factor)
        groups = self._index_of_image(group_of_image, "group_of_image")
        self.num_groups = int(groups.max()) + 1
        focus_sets = self._index_of_image(focus_set_of_image, "focus_set_of_image")
        self.num_focus_sets = int(focus_sets.max()) + 1
        # image -> group / focus set (buffers: moved with the module; rebuilt from the config on load)
        self.register_buffer("group_of_image", groups.clone(), persistent=False)
        self.register_buffer("focus_set_of_image", focus_sets.clone(), persistent=False)
        raw_K = self._raw_from_K(self._per_set(self._full(init_K), groups, self.num_groups))
        raw_focus = self._raw_from_focus(self._per_set(self._full(init_focus_disparity), focus_sets, self.num_focus_sets))
        self._store("raw_K", raw_K, self.learn_aperture)
        self._store("raw_focus", raw_focus, self.learn_focus)

    def _index_of_image(self, index: Optional[Sequence[int]], name: str) -> Tensor:
        """(num_images,) int64 set index of every image (None: one set per image); ValueError unless
        there is one non-negative index per image."""
        tensor = torch.arange(self.num_images) if index is None else torch.as_tensor(index).long()
        if tensor.shape != (self.num_images,) or (tensor < 0).any():
            raise ValueError(f"{name} needs {self.num_images} non-negative group indices")
        return tensor

    @staticmethod
    def _per_set(values: Tensor, set_of_image: Tensor, count: int) -> Tensor:
        """(count,) the mean of ``values`` (num_images,) over the images of each set (an index no image
        has: the mean of all)."""
        return torch.stack([values[set_of_image == g].mean() if bool((set_of_image == g).any()) else values.mean()
                            for g in range(count)])

    def _full(self, value: float | Tensor) -> Tensor:
        tensor = torch.as_tensor(value, dtype=torch.float32).flatten()
        if tensor.numel() == 1:
            tensor = tensor.expand(self.num_images)
        if tensor.numel() != self.num_images:
            raise ValueError(f"lens init has {tensor.numel()} values for {self.num_images} images")
        if not torch.isfinite(tensor).all() or (tensor < 0).any():
            raise ValueError("lens init values must be finite and non-negative")
        return tensor.clone()

    def _store(self, name: str, value: Tensor, learnable: bool) -> None:
        if learnable:
            self.register_parameter(name, nn.Parameter(value))
        else:
            self.register_buffer(name, value)

    def _raw_from_K(self, K: Tensor) -> Tensor:
        scaled = K / self.k_factor
        if self.aperture_param == "log":
            return torch.log(scaled.clamp_min(LOG_PARAM_MIN_K))
        if self.aperture_param == "relu":
            return (scaled - RELU_FLOOR).clamp_min(0.0)
        return inverse_softplus(scaled)

    def _raw_from_focus(self, focus: Tensor) -> Tensor:
        if self.focus_param == "relu":
            return (focus - RELU_FLOOR).clamp_min(0.0)
        return inverse_softplus(focus)

    @staticmethod
    def _activate(raw: Tensor, param: str) -> Tensor:
        if param == "log":
            return torch.exp(raw)
        if param == "relu":
            return F.relu(raw) + RELU_FLOOR
        return F.softplus(raw)

    # ----------------------------------------------------------------------------------------------
    def K(self, image_index: Tensor | int | None = None) -> Tensor:
        """Aperture slope K (pixels per unit disparity) of the given images ((M,) or all (N,)): their
        groups' K."""
        groups = self.group_of_image if image_index is None else self.group_of_image[image_index]
        raw = self.raw_K[groups]
        return self._activate(raw, self.aperture_param) * self.k_factor

    def focus_disparity(self, image_index: Tensor | int | None = None) -> Tensor:
        """Focus disparity 1/F (working units) of the given images ((M,) or all (N,)): their focus sets'."""
        sets = self.focus_set_of_image if image_index is None else self.focus_set_of_image[image_index]
        return self._activate(self.raw_focus[sets], self.focus_param)

    @torch.no_grad()
    def set_values(self, image_index: Tensor, K: Tensor | None = None, focus_disparity: Tensor | None = None,
                   *, frozen_too: bool = False) -> None:
        """Overwrite K and / or focus disparity of some images (data-driven initialisation).

        A frozen parameter is changed only with ``frozen_too`` (it is then fixed at the given value: the
        Table 6 ablation "fixed at the data-driven estimate"); otherwise values given for it are ignored.
        """
        if K is not None and (self.learn_aperture or frozen_too):
            # an image's K is its group's: the last value given for a group wins
            self.raw_K[self.group_of_image[image_index]] = self._raw_from_K(K.to(self.raw_K))
        if focus_disparity is not None and (self.learn_focus or frozen_too):
            # an image's focus is its focus set's: the last value given for a set wins
            self.raw_focus[self.focus_set_of_image[image_index]] = self._raw_from_focus(focus_disparity.to(self.raw_focus))

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        """{"lens": learnable lens parameters} (empty list when both are frozen)."""
        return {"lens": [p for p in (getattr(self, "raw_K"), getattr(self, "raw_focus")) if isinstance(p, nn.Parameter)]}

    def extra_repr(self) -> str:
        return (
            f"num_images={self.num_images}, learn_aperture={self.learn_aperture}, "
            f"learn_focus={self.learn_focus}, k_factor={self.k_factor}, aperture_param={self.aperture_param}, "
            f"focus_param={self.focus_param}, num_groups={self.num_groups}, num_focus_sets={self.num_focus_sets}"
        )


def softplus_inverse_scalar(value: float) -> float:
    """Scalar version of :func:`inverse_softplus` (for configs and docs)."""
    value = max(value, SOFTPLUS_INVERSE_MIN)
    return value + math.log(-math.expm1(-value)) if value > 20 else math.log(math.expm1(value))
