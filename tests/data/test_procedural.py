"""The procedural scene family: deterministic, the three kinds by seed, disjoint tuning / evaluation
seeds, and a generated scene whose real largest circle of confusion is the one its spec drew."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dofnerf.config import compose
from dofnerf.data.scenes.catalog import get_scene_spec, is_builtin_scene
from dofnerf.data.scenes.procedural import (
    ALL_IN_FOCUS_MAX_COC_PX,
    EVALUATION_SEEDS,
    SHALLOW_MAX_COC_PX,
    SMALL_REGION_MAX_COC_PX,
    TUNING_SEEDS,
    procedural_seed,
    procedural_spec,
    scene_kind,
)
from dofnerf.errors import ConfigError


def test_names_seeds_and_kinds():
    assert procedural_seed("proc-17") == 17 and procedural_seed("cards") is None and procedural_seed("proc-x") is None
    assert is_builtin_scene("proc-3") and is_builtin_scene("cards") and not is_builtin_scene("proc-")
    assert not set(TUNING_SEEDS) & set(EVALUATION_SEEDS) and len(EVALUATION_SEEDS) >= 8
    for seeds in (TUNING_SEEDS, EVALUATION_SEEDS):
        kinds = [scene_kind(s) for s in seeds]
        assert {"shallow", "all_in_focus", "small_region"} <= set(kinds)
    with pytest.raises(ConfigError, match="proc-<seed>"):
        get_scene_spec("nope")


def test_specs_are_deterministic_and_their_lenses_in_range():
    ranges = {"shallow": SHALLOW_MAX_COC_PX, "all_in_focus": ALL_IN_FOCUS_MAX_COC_PX, "small_region": SMALL_REGION_MAX_COC_PX}
    for seed in (*TUNING_SEEDS, *EVALUATION_SEEDS):
        a, b = procedural_spec(seed), procedural_spec(seed)
        assert a == b and a.name == f"proc-{seed}"
        kind = a.extras["kind"]
        lo, hi = ranges[kind]
        assert lo <= a.extras["max_coc_px_at_128"] <= hi
        assert a.focus_obj < a.focus_bak and a.aperture_diameter > 0
        assert 3 <= len(a.primitives) <= 9
    assert procedural_spec(0).primitives != procedural_spec(1).primitives


def test_config_accepts_procedural_scenes():
    assert compose(["data.scene=proc-101", "profile=smoke"]).data.scene == "proc-101"


@pytest.mark.slow
def test_generated_scene_blurs_as_its_spec_says(tmp_path):
    """Rendered at 64x48 with 4 views: the true largest CoC radius over the depth maps (K_true from
    lens_truth.json, depths from depth/) is at least the drawn one (objects only come nearer: slanted
    cards, spheres) and not much more."""
    from dofnerf.data.scenes.generate import generate_scene

    seed = 1  # a shallow scene with a small blur
    out = generate_scene(f"proc-{seed}", tmp_path / "scene", width=64, height=48, num_views=4)
    truth = json.loads((out / "lens_truth.json").read_text())
    spec = procedural_spec(seed)
    radius = 0.0
    for entry in truth["images"]:
        if entry["kind"] == "f11":
            continue
        depth = np.load(out / "depth" / f"{entry['index']:03d}.npy")
        disparity = 1.0 / depth[np.isfinite(depth)]
        radius = max(radius, entry["K_px_per_disparity"] * float(np.abs(disparity - entry["focus_disparity"]).max()))
    drawn = spec.extras["max_coc_px_at_128"] * 64 / 128
    assert drawn * 0.9 <= radius <= drawn * 1.6
