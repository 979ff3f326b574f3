"""The refocused score for held-out views without a sharp reference: the lens fit on its own, and a
data=path run on shallow-DoF photos that says so in metrics.json."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.ndimage import gaussian_filter

from dofnerf.ops.scatter import scatter_defocus
from dofnerf.runs.refocus import NOTE, fit_lens_to_photo, reference_block, refocused_scores
from dofnerf.runs.scores import psnr


def _view(h=72, w=96):
    rng = np.random.default_rng(0)
    rgb = torch.from_numpy(gaussian_filter(rng.random((h, w, 3)), (0.7, 0.7, 0))).float()
    disparity = torch.ones(h, w) * 0.2
    disparity[:, w // 2:] = 0.8  # two depths: background left, foreground right
    return rgb, disparity


def test_fit_recovers_a_known_blur_and_leaves_a_sharp_photo_alone():
    rgb, disparity = _view()
    K_true, focus_true = 8.0, 0.8  # the foreground in focus, the background blurred by 4.8 px
    photo = scatter_defocus(rgb[None], (K_true * (disparity - focus_true))[None], gamma=2.0)[0]
    K, focus, blurred = fit_lens_to_photo(rgb, disparity, photo, gamma=2.0)
    assert psnr(blurred, photo) > psnr(rgb, photo) + 10
    assert abs(K * (0.2 - focus)) == pytest.approx(K_true * 0.6, rel=0.15)
    K0, _, same = fit_lens_to_photo(rgb, disparity, rgb, gamma=2.0)
    assert K0 == 0.0 and torch.equal(same, rgb)


def test_refocused_scores_beat_the_plain_score_on_a_blurred_photo():
    rgb, disparity = _view()
    photo = scatter_defocus(rgb[None], (6.0 * (disparity - 0.2))[None], gamma=2.0)[0]
    scores = refocused_scores({3: {"rgb": rgb, "disparity": disparity}}, {3: photo}, gamma=2.0)
    assert scores["views"][0]["index"] == 3 and scores["psnr"] > psnr(rgb, photo) + 10


class _Scene:
    def __init__(self, sharp):
        rgb, _ = _view()
        self.images = rgb[None].repeat(2, 1, 1, 1)
        self.extras = {"reference": {"sharp": sharp, "source": "photos"}}


def test_reference_block_says_so_only_without_a_sharp_reference():
    rgb, disparity = _view()
    lines = []
    assert reference_block(_Scene(True), None, gamma=2.0, log=lines.append) == {"sharp": True, "source": "photos"}
    assert lines == []
    block = reference_block(_Scene(False), {0: {"rgb": rgb, "disparity": disparity}}, gamma=2.0, log=lines.append)
    assert block["sharp"] is False and block["note"] == NOTE and lines == ["warning: " + NOTE]
    assert block["refocused"]["psnr"] is not None


@pytest.mark.slow
def test_data_path_run_on_blurred_photos_reports_the_missing_reference(tmp_path, monkeypatch, capsys):
    """A smoke run on an LLFF folder of the built-in scene's shallow-DoF photos (no sharp reference)."""
    from dofnerf.config import compose
    from dofnerf.data.scenes.generate import builtin_scene_path
    from dofnerf.runs.run import train_run

    monkeypatch.setenv("DOFNERF_CACHE", str(tmp_path / "cache"))
    root = builtin_scene_path("cards", width=32, height=24, num_views=8, seed=0)
    photos = tmp_path / "photos"
    (photos / "images").mkdir(parents=True)
    shutil.copy(f"{root}/poses_bounds.npy", photos / "poses_bounds.npy")
    shallow = sorted(Path(root).rglob("f4_obj/*.png"))  # the foreground-focused (shallow-DoF) photos
    assert len(shallow) == 8
    for p in shallow:
        shutil.copy(p, photos / "images" / p.name)
    cfg = compose(["data=path", f"data.root={photos}", "data.holdout=4", "profile=smoke", "method=nerf",
                   f"output_root={tmp_path / 'runs'}", "trainer.enable_progress_bar=false"])
    metrics = train_run(cfg)
    out = capsys.readouterr().out
    assert "warning: the held-out views are shallow-DoF photos" in out and "data.factor=auto: factor 1" in out
    saved = json.loads((Path(metrics["identity"]["run_dir"]) / "metrics.json").read_text())
    ref = saved["reference"]
    assert ref["sharp"] is False and ref["source"] == "photos" and "no sharp reference" in ref["note"]
    assert len(ref["refocused"]["views"]) == 2 and ref["refocused"]["psnr"] is not None
    assert saved["metrics"]["psnr"] is not None  # the plain score stays beside it
