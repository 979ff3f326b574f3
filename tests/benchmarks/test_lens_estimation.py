"""The lens-estimation benchmark (python -m benchmarks.lens_estimation): variant errors, and (slow) one
smoke-sized scene end to end, with two patch counts and both refinements."""

from __future__ import annotations

import json

import pytest

from benchmarks import lens_estimation


def test_unknown_variant_is_refused(capsys):
    assert lens_estimation.main(["--variants", "default,nope"]) == 2
    assert "unknown variant(s) nope" in capsys.readouterr().err


def test_every_variant_names_known_estimator_options():
    import inspect

    from dofnerf.dof.estimate import estimate_lenses

    accepted = set(inspect.signature(estimate_lenses).parameters) | {"groups", "focus_groups", "patches", "placement"}
    for name, options in lens_estimation.VARIANTS.items():
        assert set(options) <= accepted, name


@pytest.mark.slow
def test_one_scene_end_to_end(tmp_path, capsys):
    out = tmp_path / "bench"
    code = lens_estimation.main(["--scenes", "proc-0", "--profile", "smoke", "--out", str(out), "--threads", "1",
                                 "--variants", "default,patches12_full_grid,patches8_grid"])
    assert code == 0
    result = json.loads((out / "lens_estimation.json").read_text())["proc-0"]
    # the smoke profile's patch count (the schema's 12) and the 8 of a variant, both at the default
    # (depth-guided) placement: evidence rendered once each
    assert set(result["evidence_seconds"]) == {"12-depth", "8-depth"}
    for name in ("default", "patches12_full_grid", "patches8_grid"):
        variant = result["variants"][name]
        assert variant["seconds"] > 0 and variant["images"] and all("K_true" in row for row in variant["images"])
    printed = capsys.readouterr().out
    assert "proc-0     default" in printed and "summary per variant" in printed
    # a second run reuses the pretrained field instead of training again
    assert lens_estimation.main(["--scenes", "proc-0", "--profile", "smoke", "--out", str(out), "--threads", "1",
                                 "--variants", "default"]) == 0
