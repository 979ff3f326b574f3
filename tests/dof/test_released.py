"""The released trainer's lens choices (method=dof_paper): relu positivity, the constant 0.5 and its
conversion into physical units."""

from __future__ import annotations

import pytest
import torch

from dofnerf.config import compose
from dofnerf.dof.head import lens_disparity
from dofnerf.dof.lens import RELU_FLOOR, LensParams, released_constant_lens
from dofnerf.dof.units import legacy_lens_to_physical


def test_relu_positivity_dies_below_zero_as_the_released_code():
    lens = LensParams(2, init_K=torch.tensor([0.0, 4.0]), init_focus_disparity=0.5, aperture_param="relu",
                      focus_param="relu")
    torch.testing.assert_close(lens.K(), torch.tensor([RELU_FLOOR, 4.0]), rtol=1e-6, atol=0.0)
    lens.K().sum().backward()
    assert float(lens.raw_K.grad[0]) == 0.0 and float(lens.raw_K.grad[1]) == 1.0  # the K at 0 is dead
    with pytest.raises(ValueError, match="focus_param"):
        LensParams(1, focus_param="exp")


def test_legacy_lens_to_physical_hand_values():
    # released constant: K_legacy = 0.5 x 10 = 5, focus_legacy = 0.5 -> t_F = 1 / (5 * 0.5) = 0.4,
    # physical focus d_F = 1 - 0.4 = 0.6, slope 5 * 1 / (5 * 0.4^2) = 6.25 px per unit disparity
    assert legacy_lens_to_physical(5.0, 0.5, 1.0) == (pytest.approx(6.25), pytest.approx(0.6))
    assert released_constant_lens("legacy") == (5.0, 0.5)
    assert released_constant_lens("physical", ndc_near=2.0) == (pytest.approx(12.5), pytest.approx(0.3))
    with pytest.raises(ValueError, match="outside"):
        legacy_lens_to_physical(5.0, 0.1)  # t_F = 2: behind the far plane


def test_converted_lens_blurs_like_the_legacy_one_next_to_its_focus():
    K_l, F_l = 5.0, 0.5
    K_p, F_p = legacy_lens_to_physical(K_l, F_l)
    d = torch.tensor([F_p - 0.01, F_p, F_p + 0.01], dtype=torch.float64)  # physical NDC disparities
    legacy_radius = K_l * (lens_disparity(d, units="legacy") - F_l)
    physical_radius = K_p * (d - F_p)
    torch.testing.assert_close(physical_radius, legacy_radius, rtol=0.05, atol=1e-9)


def test_dof_paper_method_sets_the_released_trainers_choices():
    cfg = compose(["method=dof_paper"])
    assert cfg.method.name == "dof_paper" and cfg.method.units == "legacy"
    assert not cfg.method.in_focus_images_as_rays and cfg.method.in_focus_radius_px == 0.0
    assert cfg.lens.init == "constant" and cfg.lens.init_K == 5.0 and cfg.lens.init_focus_disparity == 0.5
    assert cfg.lens.aperture_param == cfg.lens.focus_param == "relu" and cfg.lens.groups == "image"
    # Table 6 rows combine with it
    assert not compose(["method=dof_paper", "lens=focus_only"]).lens.learn_aperture
