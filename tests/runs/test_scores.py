"""PSNR / SSIM against closed forms; LPIPS is null without weights and loads from a hub cache."""

from __future__ import annotations

import math

import pytest
import torch

from dofnerf.runs.scores import LpipsScorer, lpips_weights_path, mean_or_none, psnr, psnr_from_mse, ssim


def test_psnr_matches_closed_form():
    target = torch.zeros(8, 8, 3)
    prediction = torch.full((8, 8, 3), 0.1)
    assert psnr(prediction, target) == pytest.approx(-10 * math.log10(float(prediction[0, 0, 0]) ** 2), abs=1e-5)


def test_ssim_is_one_for_identical_images_and_lower_otherwise():
    g = torch.Generator().manual_seed(0)
    image = torch.rand(32, 32, 3, generator=g)
    assert ssim(image, image) == pytest.approx(1.0, abs=1e-6)
    assert ssim(image, torch.rand(32, 32, 3, generator=g)) < 0.5


def test_lpips_is_none_with_a_notice_when_weights_are_missing(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "empty-hub"))
    scorer = LpipsScorer("alex")
    assert not scorer.available
    assert scorer(torch.zeros(16, 16, 3), torch.ones(16, 16, 3)) is None
    err = capsys.readouterr().err
    assert "LPIPS (alex) not computed" in err and "alexnet" in err
    assert mean_or_none([0.1, None]) is None


def test_lpips_loads_weights_from_the_hub_cache(tmp_path, monkeypatch):
    """The loading path, with (random) weights the test itself puts in a temporary hub dir."""
    import torchvision

    hub = tmp_path / "hub"
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(hub))
    path = lpips_weights_path("alex")
    path.parent.mkdir(parents=True)
    torch.manual_seed(0)
    torch.save(torchvision.models.alexnet().state_dict(), path)
    scorer = LpipsScorer("alex")
    assert scorer.available
    a = torch.rand(32, 32, 3)
    same = scorer(a, a)
    different = scorer(a, 1 - a)
    assert same == pytest.approx(0.0, abs=1e-6)
    assert different > same
    assert lpips_weights_path("vgg").name.startswith("vgg16")


def test_progress_psnr_of_a_perfect_batch_is_capped():
    assert psnr_from_mse(0.0) == pytest.approx(100.0)
    assert psnr_from_mse(0.01) == pytest.approx(20.0)


def test_preview_of_a_flat_disparity_map_is_finite():
    import numpy as np

    from dofnerf.train.callbacks import disparity_to_rgb

    assert np.isfinite(disparity_to_rgb(torch.full((4, 5), 0.3))).all()


def test_spiral_focus_depth_with_a_zero_near_bound_is_finite():
    from dofnerf.render import SPIRAL_MIN_BOUND, spiral_focus_depth

    assert math.isfinite(spiral_focus_depth(0.0, 10.0))
    assert spiral_focus_depth(0.0, 10.0) == pytest.approx(2 / (1 / SPIRAL_MIN_BOUND + 0.1))


def test_spiral_of_cameras_on_one_point_still_moves():
    from dofnerf.ops.camera_paths import spiral_path

    poses = torch.eye(3, 4, dtype=torch.float64)[None].repeat(4, 1, 1)
    path = spiral_path(poses, focus_depth=2.0, frames=6)
    assert torch.isfinite(path).all()
    assert float((path[:, :, 3] - path[0, :, 3]).norm(dim=-1).max()) > 0
