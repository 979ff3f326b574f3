"""The generalisation suite's summary on fixture metrics.json files: gains per scene and backbone, the
grid's time to NeRF's final PSNR from the curves, lens figures and the PASS / FAIL target lines."""

from __future__ import annotations

import pytest

from dofnerf.cli.suite import parse_args
from dofnerf.errors import ConfigError
from dofnerf.io import atomic_write_json
from dofnerf.report.suite import collect_suite, summarise_suite, time_to_reach, write_suite_report


def _metrics(scene, backbone, method, psnr, seconds, curve, lens=None):
    return {"status": "finished", "identity": {"scene": scene, "backbone": backbone, "method": method},
            "metrics": {"psnr": psnr}, "train_seconds": seconds, "curve": curve,
            "lens": {"summary": lens} if lens else None}


def _write(root, scene, backbone, method, *args, **kw):
    atomic_write_json(root / f"builtin-{scene}" / f"{method}-{backbone}" / "metrics.json",
                      _metrics(scene, backbone, method, *args, **kw))


def _curve(points):
    return [{"step": i, "wall_seconds": t, "psnr": p} for i, (t, p) in enumerate(points)]


@pytest.fixture()
def sweep(tmp_path):
    lens = {"K_rel_errors": [0.05, 0.1], "focus_error_fraction_max": 0.04, "shallow_taken_in_focus": 0,
            "in_focus_given_blur": 0, "K_median_rel_error": 0.075, "true_max_radius_px_max": 3.0}
    for scene, nerf, dof in (("proc-0", 20.0, 21.5), ("proc-1", 22.0, 21.95), ("proc-3", 25.0, 25.05)):
        _write(tmp_path, scene, "nerf", "nerf", nerf, 100.0, _curve([(50, nerf - 1), (100, nerf)]))
        _write(tmp_path, scene, "nerf", "dof", dof, 200.0, _curve([(100, dof - 1), (200, dof)]), lens=lens)
        # the grid reaches NeRF's final PSNR after 15 s (0.15 of NeRF's 100 s), DoF's after 30 of 200 s
        _write(tmp_path, scene, "grid", "nerf", nerf + 0.2, 40.0, _curve([(5, nerf - 2), (15, nerf), (40, nerf + 0.2)]))
        _write(tmp_path, scene, "grid", "dof", dof + 0.5, 80.0, _curve([(10, dof - 3), (30, dof + 0.1), (80, dof + 0.5)]),
               lens=lens)
    return tmp_path


def test_pairs_gains_and_targets(sweep):
    rows = collect_suite(sweep)
    assert len(rows) == 6
    proc0 = next(r for r in rows if r.scene == "proc-0" and r.backbone == "nerf")
    assert proc0.gain == pytest.approx(1.5) and proc0.kind == "shallow" and proc0.max_coc_px == 3.0
    summary = summarise_suite(rows)
    nerf = summary["backbones"]["nerf"]
    assert nerf["mean_gain_shallow"] == pytest.approx((1.5 - 0.05) / 2)  # proc-3 is all in focus
    assert nerf["worst_gain_shallow"] == pytest.approx(-0.05)
    assert nerf["max_abs_gain_all_in_focus"] == pytest.approx(0.05)
    assert nerf["K_median_rel_error"] == pytest.approx(0.075)
    assert summary["grid_nerf_median_fraction"] == pytest.approx(0.15)
    assert summary["grid_dof_median_fraction"] == pytest.approx(0.15)
    checks = {text: ok for text, ok, _ in summary["checks"]}
    assert not checks["nerf: mean gain over shallow scenes >= +1.0 dB"]  # 0.725
    assert checks["nerf: no shallow scene below -0.1 dB"]
    assert checks["grid reaches NeRF's final PSNR in <= 1/5 of its time (median scene)"]


def test_time_to_reach_and_never():
    curve = _curve([(1, 10.0), (2, 12.0), (3, 11.0)])
    assert time_to_reach(curve, 11.5) == 2.0 and time_to_reach(curve, 13.0) is None


def test_report_files_and_user_errors(sweep, tmp_path):
    text, paths = write_suite_report(sweep, tmp_path / "out")
    assert "| proc-0 | shallow |" in text and "PASS" in text and "FAIL" in text
    assert sorted(p.name for p in paths) == ["suite.csv", "suite.json", "suite.md"]
    from dofnerf.errors import DofnerfError

    with pytest.raises(DofnerfError, match="no finished cells"):
        write_suite_report(tmp_path / "out")
    with pytest.raises(ConfigError, match="seeds"):
        parse_args(["seeds=all"])
    with pytest.raises(ConfigError, match="backbones"):
        parse_args(["backbones=nerf,mlp"])
    options, passthrough = parse_args(["seeds=tuning", "backbones=grid", "profile=smoke", "output_root=/x"])
    assert options["seeds"] == "tuning" and options["backbones"] == "grid" and passthrough == ["profile=smoke", "output_root=/x"]
