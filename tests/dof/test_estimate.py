"""Lens estimation with lens groups on patches of known truth: shared K, per-image focus, in-focus groups,
the case the per-image search gets wrong (an image whose blurred region is small), and focus sets (images
of one focus setting share a focus)."""

from __future__ import annotations

import pytest
import torch

from dofnerf.dof.estimate import (
    ImageEvidence,
    K_ladder,
    estimate_lenses,
    focus_sets_of,
    image_scores,
    lens_groups,
    max_radius,
    relative_gain_of,
)
from dofnerf.dof.lens import LensParams
from dofnerf.ops.scatter import scatter_defocus

PATCH = 24


def _texture(generator: torch.Generator, count: int) -> torch.Tensor:
    """(count, P, P, 3) smooth random texture (a blurred noise, like a photograph's spectrum)."""
    noise = torch.rand(count, PATCH, PATCH, 3, generator=generator)
    return scatter_defocus(noise, torch.full((count, PATCH, PATCH), 1.2), gamma=1.0)


def _two_layer_disparity(count: int, near_fraction: float, near: float = 0.5, far: float = 0.1) -> torch.Tensor:
    """(count, P, P): a near layer over the left ``near_fraction`` of each patch, a far one elsewhere."""
    d = torch.full((count, PATCH, PATCH), far)
    d[..., : max(1, int(round(near_fraction * PATCH)))] = near
    return d


def _image(generator, *, K: float, focus: float, near_fraction: float, noise: float = 0.0, count: int = 4) -> ImageEvidence:
    sharp = _texture(generator, count)
    disparity = _two_layer_disparity(count, near_fraction)
    observed = scatter_defocus(sharp, K * (disparity - focus), gamma=2.0) if K > 0 else sharp.clone()
    field = sharp + noise * torch.randn(sharp.shape, generator=generator)  # what a pretrained field renders
    return ImageEvidence(sharp=field.clamp(0, 1), disparity=disparity, observed=observed)


def test_lens_groups_by_aperture_image_and_all():
    kinds = ["f11", "f4_bak", "f4_obj", "f4_bak"]
    assert lens_groups(kinds, "aperture") == ([0, 1, 1, 1], ["f11", "f4"])
    assert lens_groups(kinds, "auto") == ([0, 1, 1, 1], ["f11", "f4"])
    assert lens_groups(kinds, "image")[0] == [0, 1, 2, 3]
    assert lens_groups(kinds, "all")[0] == [0, 0, 0, 0]
    assert lens_groups(["f11", "f11"], "auto")[0] == [0, 1]  # nothing says the aperture: one K per image
    with pytest.raises(ValueError, match="groups"):
        lens_groups(kinds, "exif")


def test_lens_params_share_K_within_a_group_and_keep_focus_per_image():
    lens = LensParams(4, init_K=2.0, init_focus_disparity=torch.tensor([0.1, 0.2, 0.3, 0.4]),
                      group_of_image=[0, 1, 1, 1])
    assert lens.raw_K.shape == (2,)
    lens.set_values(torch.tensor([2]), K=torch.tensor([7.0]))
    torch.testing.assert_close(lens.K(), torch.tensor([2.0, 7.0, 7.0, 7.0]), rtol=1e-5, atol=0.0)
    torch.testing.assert_close(lens.focus_disparity(), torch.tensor([0.1, 0.2, 0.3, 0.4]), rtol=1e-5, atol=1e-6)
    lens.K(torch.tensor([1])).sum().backward()
    assert lens.raw_K.grad[0] == 0 and lens.raw_K.grad[1] > 0  # one image's loss moves its group's K
    with pytest.raises(ValueError, match="group"):
        LensParams(3, group_of_image=[0, 1])


def test_image_scores_mse_and_patch_log():
    per_patch = torch.tensor([[[2.0, 4.0]], [[1.0, 4.0]]], dtype=torch.float64)  # (K=2, F=1, patches=2)
    reference = torch.tensor([2.0, 4.0], dtype=torch.float64)
    mse = image_scores(per_patch, reference, "mse")
    torch.testing.assert_close(mse[:, 0], torch.tensor([1.0, 5.0 / 6.0], dtype=torch.float64))
    # patch_log: the first patch halves its error, the second keeps it: mean log ratio = log(0.5) / 2
    log = image_scores(per_patch, reference, "patch_log")
    torch.testing.assert_close(log[:, 0], torch.tensor([0.0, 0.5 * torch.log(torch.tensor(0.5)).item()],
                                                       dtype=torch.float64))
    assert relative_gain_of(float(log[1, 0]), 1, "patch_log") == pytest.approx(1 - 0.5**0.5)
    assert relative_gain_of(float(mse[1, 0]), 1, "mse") == pytest.approx(1 / 6)


@pytest.mark.slow
@pytest.mark.parametrize("search, refine_grid", [("full", False), ("climb", False), ("fast", False), ("full", True)])
def test_a_shared_aperture_is_recovered_with_each_images_focus(search, refine_grid):
    """Foreground-focused images blurred over most of the patch and background-focused ones with a
    small blurred region share one K: the group recovers it, and every image's focus (``fast``: the K
    search sees 6 of the 9 images, the other 3 get their focus at the group's K), whether the second
    pass refines one axis at a time or on the grid of both."""
    g = torch.Generator().manual_seed(0)
    K_true, near, far = 20.0, 0.5, 0.1  # 8 px of blur between the layers
    evidence, truth = {}, {}
    for i in range(9):
        fg_focused = i % 2 == 0
        focus = near if fg_focused else far
        evidence[i] = _image(g, K=K_true, focus=focus, near_fraction=0.75 if fg_focused else 0.2, noise=0.02)
        truth[i] = focus
    groups = {i: 0 for i in evidence}
    estimates = estimate_lenses(evidence, groups, gamma=2.0, patch_size=PATCH, in_focus_max_radius_px=1.0,
                                search=search, refine_grid=refine_grid)
    K = estimates[0].K
    assert all(e.K == K for e in estimates.values()) and not estimates[0].in_focus
    assert K == pytest.approx(K_true, rel=0.15)
    for i, e in estimates.items():
        assert abs(e.focus_disparity - truth[i]) < 0.1 * (near - far), (i, e.focus_disparity, truth[i])
        assert e.max_radius_px == pytest.approx(max_radius(evidence[i].disparity, K, e.focus_disparity))


def _averaged_field_image(generator, *, K: float, focus: float, near_fraction: float) -> ImageEvidence:
    """An image as a field pretrained on alternating captures sees it: the field renders the average
    of the foreground-focused and the background-focused blur of every place (each region is sharp in
    half of the photos), the photo is the capture with ``focus``."""
    sharp = _texture(generator, 4)
    disparity = _two_layer_disparity(4, near_fraction)
    fg, bg = (scatter_defocus(sharp, K * (disparity - f), gamma=2.0) for f in (0.5, 0.1))
    observed = fg if focus == 0.5 else bg
    return ImageEvidence(sharp=0.5 * (fg + bg), disparity=disparity, observed=observed)


@pytest.mark.slow
def test_per_image_search_misjudges_a_small_blurred_region_that_the_group_gets_right():
    """The failure the groups fix: with a field that averages the two captures, a background-focused
    image whose blurred foreground is a sliver of the patches is explained almost as well unblurred, so
    its own search underestimates its aperture; its group (which holds foreground-focused images of
    the same lens) recovers it."""
    g = torch.Generator().manual_seed(3)
    evidence = {0: _averaged_field_image(g, K=20.0, focus=0.5, near_fraction=0.75),
                1: _averaged_field_image(g, K=20.0, focus=0.5, near_fraction=0.7),
                2: _averaged_field_image(g, K=20.0, focus=0.1, near_fraction=0.1)}
    alone = estimate_lenses(evidence, {0: 0, 1: 1, 2: 2}, gamma=2.0, patch_size=PATCH, in_focus_max_radius_px=1.0)
    grouped = estimate_lenses(evidence, {0: 0, 1: 0, 2: 0}, gamma=2.0, patch_size=PATCH, in_focus_max_radius_px=1.0)
    assert alone[2].in_focus or abs(alone[2].K - 20.0) > abs(grouped[2].K - 20.0)
    assert not grouped[2].in_focus
    assert abs(grouped[2].focus_disparity - 0.1) < 0.04


def test_spread_subset_keeps_both_kinds_and_fast_search_skips_the_large_rungs(monkeypatch):
    from dofnerf.dof import estimate

    assert estimate.spread_subset(list(range(10)), 4) == [0, 2, 5, 7]
    assert estimate.spread_subset([3, 4], 6) == [3, 4] and estimate.spread_subset([1, 2], None) == [1, 2]
    g = torch.Generator().manual_seed(1)
    evidence = {i: _image(g, K=2.0, focus=0.5 if i % 2 == 0 else 0.1, near_fraction=0.5, noise=0.01) for i in range(4)}
    seen = []
    original = estimate.grid_search_lens

    def spy(sharp, disparity, observed, K_candidates, focus_candidates, **kw):
        seen.append(float(K_candidates.max()))
        return original(sharp, disparity, observed, K_candidates, focus_candidates, **kw)

    monkeypatch.setattr(estimate, "grid_search_lens", spy)
    top = float(K_ladder(0.4, PATCH).max())
    estimate.estimate_lenses(evidence, {i: 0 for i in evidence}, gamma=2.0, patch_size=PATCH, in_focus_max_radius_px=0.5,
                             search="full")
    assert max(seen) == pytest.approx(top)  # the full search scores the ladder's top rung
    seen.clear()
    fast = estimate.estimate_lenses(evidence, {i: 0 for i in evidence}, gamma=2.0, patch_size=PATCH,
                                    in_focus_max_radius_px=0.5, search="fast")
    assert max(seen) <= top / 2  # a small true K: the climb stops two rungs past it, before the top
    assert fast[0].K == pytest.approx(2.0, rel=0.3)
    seen.clear()
    climb = estimate.estimate_lenses(evidence, {i: 0 for i in evidence}, gamma=2.0, patch_size=PATCH,
                                     in_focus_max_radius_px=0.5, search="climb")
    assert max(seen) <= top / 2  # the same climb, on every image
    assert climb[0].K == pytest.approx(2.0, rel=0.3)
    with pytest.raises(ValueError, match="search"):
        estimate.estimate_lenses(evidence, {i: 0 for i in evidence}, gamma=2.0, patch_size=PATCH,
                                 in_focus_max_radius_px=0.5, search="slow")


@pytest.mark.slow
def test_a_sharp_group_seen_by_a_noisy_field_is_in_focus():
    """All-in-focus images and a field with noise: the best blur only smooths the noise (under a pixel),
    so the group is in focus (K = 0) and no image is given a blur."""
    g = torch.Generator().manual_seed(5)
    evidence = {i: _image(g, K=0.0, focus=0.3, near_fraction=0.5, noise=0.05) for i in range(4)}
    estimates = estimate_lenses(evidence, {i: 0 for i in evidence}, gamma=2.0, patch_size=PATCH,
                                in_focus_max_radius_px=1.0)
    assert all(e.in_focus and e.K == 0.0 and e.max_radius_px == 0.0 for e in estimates.values())
    # the rule switched off: the search then smooths the noise with some small blur
    loose = estimate_lenses(evidence, {i: 0 for i in evidence}, gamma=2.0, patch_size=PATCH, in_focus_max_radius_px=0.0)
    assert all(e.max_radius_px < 2.0 for e in loose.values())


def test_climb_scores_every_image_and_refines_one_axis_at_a_time(monkeypatch):
    """``climb`` keeps every image in the K search (``fast`` only 6 of a group); the default second pass
    scores 9 K at each image's coarse focus, then 9 focus values at the refined K (``refine_grid``: the
    9 x 9 grid)."""
    from dofnerf.dof import estimate

    g = torch.Generator().manual_seed(2)
    evidence = {i: _image(g, K=8.0, focus=0.5 if i % 2 == 0 else 0.1, near_fraction=0.5, noise=0.01, count=2)
                for i in range(8)}
    calls = []
    original = estimate.grid_search_lens

    def spy(sharp, disparity, observed, K_candidates, focus_candidates, **kw):
        calls.append((id(sharp), K_candidates.numel(), focus_candidates.numel()))
        return original(sharp, disparity, observed, K_candidates, focus_candidates, **kw)

    monkeypatch.setattr(estimate, "grid_search_lens", spy)
    ids = {id(e.sharp): i for i, e in evidence.items()}

    def searched(search, refine_grid=False):
        calls.clear()
        estimate.estimate_lenses(evidence, {i: 0 for i in evidence}, gamma=2.0, patch_size=PATCH,
                                 in_focus_max_radius_px=0.5, search=search, refine_grid=refine_grid)
        choose_K = {ids[c[0]] for c in calls if (c[1], c[2]) == (9, 1)}  # the images that choose K
        shapes = [(c[1], c[2]) for c in calls if ids[c[0]] == 0]
        return choose_K, shapes

    choose_K, shapes = searched("climb")
    assert choose_K == set(evidence)
    assert shapes[-2:] == [(9, 1), (1, 9)]  # K at the coarse focus, then focus at that K
    choose_K, _ = searched("fast")
    assert choose_K == set(estimate.spread_subset(sorted(evidence), estimate.FAST_SEARCH_IMAGES))
    _, shapes = searched("full", refine_grid=True)
    assert shapes[-1] == (9, 9)


def test_K_ladder_reaches_a_quarter_patch_over_the_span():
    ladder = K_ladder(0.4, 32, count=10)
    assert float(ladder[0]) == 0.0 and ladder.shape == (10,)
    assert float(ladder[-1]) * 0.4 == pytest.approx(0.25 * 32)
    torch.testing.assert_close(ladder[2:] / ladder[1:-1], torch.full((8,), 2.0))


def test_field_blur_is_the_mean_squared_radius_and_the_residual_adds_to_it():
    from dofnerf.dof.init import field_blur_of, residual_radius

    disparity = torch.tensor([[[0.1, 0.5]]])  # (M=1, 1, 2): a far and a near pixel
    # 4 training images: two of this group (focus 0.5 and 0.1), two of another group (K 10, focus 0.3)
    blur = field_blur_of(disparity, torch.tensor([0.5, 0.1]), torch.tensor([[10.0, 0.3], [10.0, 0.3]]), total_images=4)
    torch.testing.assert_close(blur.own, torch.tensor([[[0.16 / 4, 0.16 / 4]]]))
    torch.testing.assert_close(blur.other, torch.tensor([[[2 * 4.0 / 4, 2 * 4.0 / 4]]]))
    # K = 20, focus 0.5: the capture's radius is 8 px at the far pixel, the field's sqrt(400 * 0.04 + 2) px
    r = residual_radius(disparity, torch.tensor([20.0]), torch.tensor([0.5]), blur)
    assert r.shape == (1, 1, 1, 2)
    assert float(r[0, 0, 0, 0]) == pytest.approx(-(64.0 - 18.0) ** 0.5, rel=1e-5)  # sign of d - d_F kept
    # the near pixel is in focus in this capture but blurred in the field: nothing to add (the clamp at 0)
    assert float(r[0, 0, 0, 1]) == 0.0
    # a sharp field (no blur terms) gives the plain radius
    zero = field_blur_of(disparity, torch.zeros(0), torch.zeros(0, 2), total_images=1)
    zero.own.zero_()
    torch.testing.assert_close(residual_radius(disparity, torch.tensor([20.0]), torch.tensor([0.5]), zero),
                               (20.0 * (disparity - 0.5))[None])


@pytest.mark.slow
def test_field_blur_mean_corrects_the_low_aperture_of_an_averaged_field():
    """A field that averages the foreground- and background-focused captures is itself blurred where
    half of them are, so the plain search explains the photos with too small a K; taking the field's
    blur (the mean squared radius of the training images) into account recovers it."""
    g = torch.Generator().manual_seed(3)
    evidence = {i: _averaged_field_image(g, K=20.0, focus=0.5 if i % 2 == 0 else 0.1,
                                         near_fraction=0.6 if i % 2 == 0 else 0.3) for i in range(6)}
    groups = {i: 0 for i in evidence}
    plain = estimate_lenses(evidence, groups, gamma=2.0, patch_size=PATCH, in_focus_max_radius_px=1.0)
    corrected = estimate_lenses(evidence, groups, gamma=2.0, patch_size=PATCH, in_focus_max_radius_px=1.0,
                                field_blur="mean")
    assert plain[0].K < 0.75 * 20.0
    assert corrected[0].K == pytest.approx(20.0, rel=0.15)
    for i, e in corrected.items():
        assert e.focus_disparity == pytest.approx(0.5 if i % 2 == 0 else 0.1, abs=0.04)
    with pytest.raises(ValueError, match="field_blur"):
        estimate_lenses(evidence, groups, gamma=2.0, patch_size=PATCH, in_focus_max_radius_px=1.0, field_blur="max")



def test_focus_sets_by_setting_image_and_auto():
    kinds = ["f4_obj", "f4_bak", "f11", "f4_obj", "f4_bak"]
    assert focus_sets_of(kinds, "setting") == [0, 1, 2, 0, 1]
    assert focus_sets_of(kinds, "auto") == [0, 1, 2, 0, 1]
    assert focus_sets_of(kinds, "image") == [0, 1, 2, 3, 4]
    assert focus_sets_of(["photo", "photo"], "auto") == [0, 1]  # nothing says the focus setting
    assert focus_sets_of(["photo", "photo"], "setting") == [0, 0]
    with pytest.raises(ValueError, match="focus groups"):
        focus_sets_of(kinds, "exif")


def test_a_bad_focus_groups_value_is_a_config_error_naming_the_key():
    from dofnerf.config import compose, validate_train_config
    from dofnerf.errors import ConfigError

    with pytest.raises(ConfigError, match="lens.focus_groups"):
        validate_train_config(compose(["lens.focus_groups=exif"]))


def test_lens_params_share_focus_within_a_focus_set():
    lens = LensParams(4, init_K=2.0, init_focus_disparity=torch.tensor([0.1, 0.3, 0.2, 0.4]),
                      focus_set_of_image=[0, 1, 0, 1])
    assert lens.raw_focus.shape == (2,)
    # each set starts at the mean of its images' initial values
    torch.testing.assert_close(lens.focus_disparity(), torch.tensor([0.15, 0.35, 0.15, 0.35]), rtol=1e-5, atol=1e-6)
    lens.set_values(torch.tensor([2]), focus_disparity=torch.tensor([0.25]))
    torch.testing.assert_close(lens.focus_disparity(), torch.tensor([0.25, 0.35, 0.25, 0.35]), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(lens.K(), torch.full((4,), 2.0), rtol=1e-5, atol=0.0)  # one K per image still
    lens.focus_disparity(torch.tensor([0])).sum().backward()
    assert lens.raw_focus.grad[0] > 0 and lens.raw_focus.grad[1] == 0  # one image's loss moves its set's focus
    with pytest.raises(ValueError, match="focus_set_of_image"):
        LensParams(3, focus_set_of_image=[0, -1, 0])


def _flat_image(generator, *, K: float, focus: float, disparity_value: float, count: int = 4) -> ImageEvidence:
    """An image whose patches all lie at one depth, blurred by K |d - focus|: its own disparities say
    nothing of where the focus is."""
    sharp = _texture(generator, count)
    disparity = torch.full((count, PATCH, PATCH), disparity_value)
    observed = scatter_defocus(sharp, K * (disparity - focus), gamma=2.0)
    return ImageEvidence(sharp=sharp.clone(), disparity=disparity, observed=observed)


@pytest.mark.slow
@pytest.mark.parametrize("search, refine", [("climb", True), ("climb", False), ("fast", True)])
def test_a_focus_set_places_the_focus_of_an_image_that_cannot_tell_it(search, refine):
    """Six foreground-focused images that show both layers and a seventh, taken with the same focus
    setting, whose patches all lie on the far layer: its own focus candidates (quantiles of its
    disparity) are all at the far layer, so the per-image search leaves it unblurred; in a focus set it
    gets the set's focus (with ``fast`` it is the image outside the K search and takes the set's focus
    found by the others; without the refinement the coarse candidates must be the set's)."""
    g = torch.Generator().manual_seed(5)
    K_true, near, far = 20.0, 0.5, 0.1
    evidence = {i: _image(g, K=K_true, focus=near, near_fraction=0.6, noise=0.01) for i in range(6)}
    evidence[6] = _flat_image(g, K=K_true, focus=near, disparity_value=far)
    groups = {i: 0 for i in evidence}
    options = dict(gamma=2.0, patch_size=PATCH, in_focus_max_radius_px=1.0, search=search, refine=refine)
    alone = estimate_lenses(evidence, groups, **options)
    shared = estimate_lenses(evidence, groups, focus_sets={i: 0 for i in evidence}, **options)
    assert abs(alone[6].focus_disparity - far) < 0.02  # unblurred: the wrong lens for it
    assert len({e.focus_disparity for e in shared.values()}) == 1  # one focus for the set
    assert abs(shared[6].focus_disparity - near) < 0.1 * (near - far)
    assert shared[6].K == pytest.approx(K_true, rel=0.15 if refine else 0.5)  # unrefined: the ladder doubles
    assert shared[6].mse < 0.25 * alone[6].mse


def test_one_focus_set_per_image_is_the_per_image_search():
    g = torch.Generator().manual_seed(2)
    evidence = {i: _image(g, K=12.0, focus=0.5 if i % 2 else 0.1, near_fraction=0.5, noise=0.02, count=2)
                for i in range(3)}
    options = dict(gamma=2.0, patch_size=PATCH, in_focus_max_radius_px=1.0)
    plain = estimate_lenses(evidence, {i: 0 for i in evidence}, **options)
    singletons = estimate_lenses(evidence, {i: 0 for i in evidence}, focus_sets={i: 10 + i for i in evidence}, **options)
    assert plain == singletons
