"""Training on the built-in ``hard`` scene (black void, tiny 20x-white lights, very strong blur) through
both phases at profile=smoke size, without a single non-finite value.

The watchdog is on (the default), so a NaN or inf in the loss or in any gradient at any step raises
NonFiniteError and fails the test; on top of that the run must finish with finite metrics and finite
learned lens values. Variants: the default method (gamma 2, physical units, data-driven lens init), the
render helpers' gamma 4 with the released trainer's legacy units, a constant lens init with a large
aperture so that the scatter runs with radii of several pixels at every joint step, and two with a
softplus density so that the whole field is alive and learning (see VARIANTS). In every variant the
scatter runs and its gradient moves an aperture; in the strong-blur one it runs at every joint step.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from dofnerf.config import compose
from dofnerf.runs.load import load_run
from dofnerf.runs.run import train_run

from tests.integration.conftest import smoke_overrides

# every test here trains a run (seconds each): the slow tier
pytestmark = pytest.mark.slow

VARIANTS = {
    "default": [],
    "gamma4-legacy": ["method.gamma=4", "method.units=legacy"],
    # K = 8 px per unit disparity from the first joint step: |S| up to ~4 px on 8 x 8 patches
    "strong-blur": ["lens.init=constant", "lens.init_K=8", "lens.init_focus_disparity=0.9"],
    # The smoke NeRF's density is already softplus (backbone_profile/nerf_smoke.yaml; with relu this
    # seed's width-16 fine network starts dead: raw density < 0 at every sample, no gradient, a flat
    # curve). These two set it explicitly, whatever the profile says, and assert that the field
    # demonstrably learns (the curve moves) while the scatter runs.
    "live-field": ["backbone.density_activation=softplus"],
    "live-field-gamma4-legacy": ["backbone.density_activation=softplus", "method.gamma=4", "method.units=legacy"],
}
LIVE = {"live-field", "live-field-gamma4-legacy"}
#: Relative change of an aperture that counts as "moved": one Adam step of the lens moves raw K by about
#: lens.lr (1e-2, a relative change of K of ~1e-2 under the log parametrisation), a zero gradient by 0.
MOVED_REL = 1e-6


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_hard_scene_trains_through_both_phases(tmp_path, variant):
    cfg = compose(smoke_overrides(tmp_path, "data.scene=hard", "threads=1", *VARIANTS[variant]))
    assert cfg.watchdog.enabled  # a non-finite value would raise NonFiniteError
    metrics = train_run(cfg)
    assert metrics["status"] == "finished"
    assert metrics["steps"] == int(cfg.train.steps) and int(cfg.train.pretrain_steps) < int(cfg.train.steps)
    assert metrics["identity"]["scene"] == "hard"
    m = metrics["metrics"]
    assert _finite(m["psnr"]) and _finite(m["ssim"])
    assert metrics["views"] and all(_finite(v["psnr"]) and _finite(v["ssim"]) for v in metrics["views"])
    assert all(_finite(p["psnr"]) for p in metrics["curve"])
    lens = metrics["lens"]
    assert lens is not None
    for row in lens["per_image"]:
        assert _finite(row["K"]) and row["K"] >= 0 and _finite(row["focus_disparity"]) and row["focus_disparity"] > 0
    summary = lens["summary"]
    joint_steps = int(cfg.train.steps) - int(cfg.train.pretrain_steps)
    # every joint step either scattered its patch, skipped an in-focus patch, or trained an in-focus
    # image on rays (method.in_focus_images_as_rays)
    assert summary["scatter_steps"] + summary["scatter_skipped_in_focus"] + summary["in_focus_ray_steps"] == joint_steps
    # the scatter really runs (the hard scene is out of focus: the lens search finds blur), and every
    # constant-init joint step of the strong-blur variant scatters
    assert summary["scatter_steps"] >= 1, summary
    if variant == "strong-blur":
        assert summary["scatter_steps"] == joint_steps  # the scatter ran at every joint step
    # the lens learns only through the scatter: an aperture moved from where the joint phase started it
    # (a scatter without a gradient to K, or no scatter at all, leaves every K where it started)
    _, _, module = load_run(Path(str(cfg.hydra.run.dir)))
    final_K = module.lens.K().double().tolist()  # working units, as the init report and lens.init_K
    if lens["init"]:
        start_K = {int(i): float(row["K"]) for i, row in lens["init"].items()}
    else:
        start_K = {int(r["index"]): float(cfg.lens.init_K) for r in lens["per_image"]}
    # (images the search found in focus start at K = 0, which the positive parametrisation cannot hold
    # exactly: they are left out)
    moved = [i for i, k in start_K.items() if k > 0 and abs(final_K[i] - k) > MOVED_REL * k]
    assert moved, ("no aperture moved: the scatter gave the lens no gradient", start_K, final_K)
    if variant in LIVE:
        assert summary["scatter_steps"] >= 1
        curve = [p["psnr"] for p in metrics["curve"]]
        assert len(set(curve)) > 1, curve  # the field changed between curve points: it trained
    print(f"[reliability] hard scene {variant}: PSNR {m['psnr']:.3f} SSIM {m['ssim']:.4f}, "
          f"scatter ran {summary['scatter_steps']} / skipped {summary['scatter_skipped_in_focus']} joint steps, "
          f"K {[round(r['K'], 3) for r in lens['per_image']]}")
    run_dir = Path(metrics["identity"]["run_dir"])
    assert not list(run_dir.rglob("debug-nonfinite-*.ckpt"))
