"""The grid fit check (``python -m benchmarks.fitcheck``, outside the installed package): its scene
loading, its round-robin variants and its command-line parsing."""

from __future__ import annotations

import math

import pytest
import torch

from benchmarks import fitcheck
from dofnerf.backbones.grid.model import GridBackbone
from dofnerf.runs.scores import psnr
from dofnerf.testing.scene import load_plane_scene

from tests.backbones import TINY, scene_info


def test_fitcheck_scene_is_consistent(tmp_path):
    """The fit-check layout of a loaded scene: every view's rays and colours, the test views held out."""
    loaded = load_plane_scene(tmp_path / "scene", num_views=4, height=6, width=8, holdout=2)
    scene = fitcheck.FitScene.from_scene(loaded)
    assert scene.rgb.shape == (4 * 48, 3) and len(scene.rays) == 4 * 48
    assert scene.rays.ndc and torch.isfinite(scene.rays.directions).all()
    assert scene.held_out() == (0, 2) and scene.info.num_images == 4
    assert math.isfinite(psnr(scene.rgb, scene.rgb * 0.5))


@pytest.mark.slow
def test_fitcheck_fits_a_built_in_scene_and_scores_every_test_view():
    scene = fitcheck.builtin_scene("cards", overrides=["profile=smoke"])  # the smoke size: 32 x 24, 8 views
    assert scene.height == 24 and scene.width == 32 and scene.num_views == 8
    assert len(scene.rays) == scene.rgb.shape[0] == 8 * 24 * 32
    assert scene.held_out() == (0, 4)
    torch.manual_seed(0)
    model = GridBackbone(scene_info=scene_info(scene.num_views), **TINY)
    history = fitcheck.fit(model, scene, steps=4, batch=64, eval_every=4, log=lambda _: None, lr_decay=0.1)
    assert [h["step"] for h in history] == [0, 4] and all(math.isfinite(h["psnr"]) for h in history)
    assert fitcheck._value("field") == "field" and fitcheck._value("[33, 65]") == [33, 65]


@pytest.mark.slow
def test_fitcheck_round_robin_variants_train_as_they_would_alone(tmp_path):
    """fit_variants steps several models in turn; each must get the batches and random draws of a plain
    fit of it (own generator, own global RNG state), so only the timing differs."""
    scene = fitcheck.FitScene.from_scene(load_plane_scene(tmp_path / "scene", num_views=4, height=12, width=16))

    def model(**extra):
        torch.manual_seed(0)
        return GridBackbone(scene_info=scene_info(scene.num_views), **{**TINY, "occupancy_warmup_steps": 2,
                                                                      **extra})

    fast = {"steps": 6, "batch": 32, "eval_every": 3, "lr_scale": 20.0, "log": lambda _: None}
    alone = fitcheck.fit(model(), scene, **fast)
    together = fitcheck.fit_variants({"a": model(), "b": model(num_samples=4)}, scene, **fast)
    assert [h["psnr"] for h in together["a"]] == [h["psnr"] for h in alone]
    assert [h["psnr"] for h in together["b"]] != [h["psnr"] for h in alone]
    # with parameter averages the evaluation reads them (a different, still finite PSNR)
    averaged = fitcheck.fit(model(), scene, ema_decay=0.9, **fast)
    assert averaged[-1]["psnr"] != alone[-1]["psnr"] and math.isfinite(averaged[-1]["psnr"])
    assert fitcheck.parse_variant("x:num_samples=16,resolutions=[17;65]") == (
        "x", {"num_samples": 16, "resolutions": [17, 65]})
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        fitcheck.parse_variant("x:num_samples")


