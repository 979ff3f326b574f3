"""The scaling benchmark (python -m benchmarks.scaling): plateau time, exponent fit, table rows, the
run plan, argument errors, and (slow) one --quick run end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from benchmarks import scaling
from dofnerf.testing.cli import run_cli

REPO = Path(__file__).resolve().parents[2]


def test_seconds_to_within_plateau():
    curve = [{"step": 0, "wall_seconds": 0.0, "psnr": 10.0}, {"step": 1, "wall_seconds": 2.0, "psnr": 19.6},
             {"step": 2, "wall_seconds": 4.0, "psnr": 19.8}, {"step": 3, "wall_seconds": 6.0, "psnr": 20.0}]
    assert scaling.seconds_to_within(curve, 20.0) == 4.0  # 19.6 is 0.4 dB short, 19.8 within 0.3
    assert scaling.seconds_to_within(curve, 20.0, tolerance_db=0.5) == 2.0
    assert scaling.seconds_to_within(curve, None) is None
    assert scaling.seconds_to_within(curve, 25.0) is None
    assert scaling.seconds_to_within([{"wall_seconds": 1.0, "psnr": None}], 20.0) is None


def test_fit_exponent_recovers_power_laws():
    xs = [128 * 96, 256 * 192, 504 * 378]
    assert scaling.fit_exponent(xs, [3e-4 * x for x in xs]) == pytest.approx(1.0)
    assert scaling.fit_exponent(xs, [5.0, 5.0, 5.0]) == pytest.approx(0.0, abs=1e-12)
    assert scaling.fit_exponent(xs, [x ** 1.5 for x in xs]) == pytest.approx(1.5)
    # missing or non-positive values are left out; fewer than two sizes: no exponent
    assert scaling.fit_exponent(xs, [2.0, None, 2.0 * (xs[2] / xs[0]) ** 0.5]) == pytest.approx(0.5)
    assert scaling.fit_exponent(xs, [None, None, 1.0]) is None
    assert scaling.fit_exponent([10, 10], [1.0, 2.0]) is None


def test_row_from_metrics_reads_every_cost():
    metrics = {"steps": 10, "train_seconds": 5.0, "metrics": {"psnr": 20.0}, "peak_memory_mb": 900.0,
               "render_seconds_per_image": 0.5, "device": "cpu",
               "timing_ms": {"pretrain_step_ms": 30.0, "joint_step_ms": 40.0}, "lens_search_seconds": 1.5,
               "curve": [{"wall_seconds": 1.0, "psnr": 15.0}, {"wall_seconds": 3.0, "psnr": 19.9}]}
    row = scaling.row_from_metrics(metrics, backbone="grid", method="dof", width=128, height=96, views=24)
    assert row["pixels"] == 128 * 96 and row["lens_search_seconds"] == 1.5 and row["seconds_to_plateau"] == 3.0
    assert all(row[c] is not None for c in scaling.COSTS)
    lines = scaling.table_markdown([row])
    assert lines[2].startswith("| grid | dof | 128x96 | 24 |") and "| 1.50 |" in lines[2]
    assert scaling.row_from_metrics({}, backbone="grid", method="nerf", width=1, height=1, views=1)["psnr"] is None


def test_plan_lists_shared_cells_once_and_parses_arguments():
    class A:
        sizes = [(128, 96), (256, 192)]
        size_views = 24
        views = [12, 24, 48]
        views_size = (128, 96)

    assert scaling.plan(A) == [(128, 96, 24, "both"), (256, 192, 24, "size"), (128, 96, 12, "views"),
                               (128, 96, 48, "views")]
    size_pairs, view_pairs = [("grid", "nerf"), ("grid", "dof")], [("grid", "dof")]
    assert scaling.cell_pairs("both", size_pairs, view_pairs) == [("grid", "nerf", "size"), ("grid", "dof", "both")]
    assert scaling.cell_pairs("views", size_pairs, view_pairs) == [("grid", "dof", "views")]
    assert scaling.cell_pairs("size", size_pairs, view_pairs) == [("grid", "nerf", "size"), ("grid", "dof", "size")]
    assert scaling.parse_size("504x378") == (504, 378)
    assert scaling.parse_pairs("grid/dof,nerf/nerf") == [("grid", "dof"), ("nerf", "nerf")]
    for bad, fn in (("504", scaling.parse_size), ("0x3", scaling.parse_size), ("grid", scaling.parse_pairs)):
        with pytest.raises(SystemExit, match="error:"):
            fn(bad)
    with pytest.raises(SystemExit, match="--steps"):
        scaling.main(["--steps", "ten", "--out", "/nonexistent/never-written"])


def test_exponents_per_pair():
    rows = [dict(backbone="grid", method="dof", pixels=p, views=8, **{c: float(p) for c in scaling.COSTS})
            for p in (100, 400)]
    fits = scaling.exponents(rows, "pixels")
    assert set(fits) == {"grid/dof"} and all(v == pytest.approx(1.0) for v in fits["grid/dof"].values())


@pytest.mark.slow
def test_quick_run_writes_table_json_and_plot(tmp_path):
    out = tmp_path / "scaling"
    proc = run_cli("benchmarks.scaling", "--quick", "--pairs", "grid/dof", "--out", str(out), cwd=REPO, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((out / "scaling.json").read_text())
    rows = result["rows"]
    assert [(r["width"], r["views"], r["series"]) for r in rows] == [(32, 8, "both"), (48, 8, "size"), (32, 6, "views")]
    for r in rows:
        assert r["psnr"] is not None and math.isfinite(r["psnr"])
        assert r["joint_ms_per_step"] > 0 and r["lens_search_seconds"] > 0 and r["peak_memory_mb"] > 0
        assert r["render_seconds_per_image"] > 0
    assert result["exponents"]["pixels"]["grid/dof"]["render_seconds_per_image"] is not None
    assert "| grid | dof | 48x36 | 8 |" in (out / "scaling.md").read_text()
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        assert result["plot"] is None and "matplotlib" in result["plot_note"]
    else:
        assert result["plot"] == "scaling.png" and (out / "scaling.png").read_bytes()[:4] == b"\x89PNG"


def test_collect_only_tabulates_finished_runs_and_lists_the_rest(tmp_path):
    out = tmp_path / "bench"
    scene = "cards-32x24-n8-aa1-ls2"
    run = out / "runs" / f"path-{scene}" / "dof-grid-learn_both-smoke-s0-h0"
    run.mkdir(parents=True)
    (run / "metrics.json").write_text(json.dumps({
        "steps": 12, "metrics": {"psnr": 12.0}, "peak_memory_mb": 900.0, "render_seconds_per_image": 0.1,
        "timing_ms": {"pretrain_step_ms": 30.0, "joint_step_ms": 40.0}, "lens_search_seconds": 0.5,
        "curve": [{"wall_seconds": 1.0, "psnr": 12.0}], "device": "cpu"}))
    assert scaling.main(["--quick", "--pairs", "grid/dof", "--collect-only", "--out", str(out)]) == 0
    result = json.loads((out / "scaling.json").read_text())
    assert [(r["width"], r["views"]) for r in result["rows"]] == [(32, 8)]
    assert result["not_run"] == ["grid/dof 48x36 8 views", "grid/dof 32x24 6 views"]
    assert "Not run (no finished run)" in (out / "scaling.md").read_text()
    assert not (out / "scenes").exists()  # nothing generated, nothing trained


def _row(width, repeat, pretrain, joint, method="dof"):
    return dict(backbone="grid", method=method, width=width, height=width * 3 // 4, pixels=width * width * 3 // 4,
                views=24, series="size", repeat=repeat, steps=10, psnr=20.0 + repeat, train_seconds=1.0,
                pretrain_ms_per_step=pretrain, joint_ms_per_step=joint, seconds_to_plateau=None,
                peak_memory_mb=900.0, lens_search_seconds=1.0, render_seconds_per_image=0.1, run_dir=None)


def test_repeats_give_medians_variation_across_sizes_and_spread():
    # two sizes x three repeats: one slow repeat per size does not move the medians
    rows = [_row(128, 0, 30.0, 50.0), _row(128, 1, 40.0, 52.0), _row(128, 2, 31.0, 51.0),
            _row(256, 0, 33.0, 55.0), _row(256, 1, 32.0, 54.0), _row(256, 2, 24.0, None)]
    cells = scaling.median_rows(rows)
    assert [(c["width"], c["repeats"]) for c in cells] == [(128, 3), (256, 3)]
    assert cells[0]["pretrain_ms_per_step"] == 31.0 and cells[1]["pretrain_ms_per_step"] == 32.0
    assert cells[1]["joint_ms_per_step"] == pytest.approx(54.5)  # the median of the two runs that have one
    assert cells[0]["psnr"] == 21.0 and cells[0]["seconds_to_plateau"] is None
    variation = scaling.size_variation(cells)["grid/dof"]
    assert variation["pretrain_ms_per_step"] == pytest.approx(32.0 / 31.0 - 1.0)
    assert variation["joint_ms_per_step"] == pytest.approx(54.5 / 51.0 - 1.0)
    spread = scaling.repeat_spread(rows)
    assert spread["grid/dof 128x96 24"]["pretrain_ms_per_step"] == pytest.approx(10.0 / 31.0)
    assert spread["grid/dof 256x192 24"]["joint_ms_per_step"] == pytest.approx(1.0 / 54.5)
    # one size or one repeat: no figure rather than a zero
    assert scaling.size_variation(cells[:1])["grid/dof"]["pretrain_ms_per_step"] is None
    assert scaling.repeat_spread(rows[:1])["grid/dof 128x96 24"]["pretrain_ms_per_step"] is None
    lines = scaling.variation_markdown("t", {"grid/dof": variation})
    assert lines[-1] == "| grid/dof | 3% | 7% |"


def test_collect_only_with_repeats_reads_each_seed(tmp_path):
    out = tmp_path / "bench"
    scene = "cards-32x24-n8-aa1-ls2"
    for seed, ms in ((0, 30.0), (1, 36.0), (10, 99.0)):  # seed 10 must not be read as seed 1
        run = out / "runs" / f"path-{scene}" / f"dof-grid-learn_both-smoke-s{seed}-h{seed}"
        run.mkdir(parents=True)
        (run / "metrics.json").write_text(json.dumps({
            "steps": 12, "metrics": {"psnr": 12.0}, "timing_ms": {"pretrain_step_ms": ms, "joint_step_ms": 40.0},
            "curve": [], "device": "cpu"}))
    assert scaling.main(["--quick", "--pairs", "grid/dof", "--repeats", "2", "--collect-only", "--out", str(out)]) == 0
    result = json.loads((out / "scaling.json").read_text())
    assert [(r["width"], r["repeat"], r["pretrain_ms_per_step"]) for r in result["rows"]] == [(32, 0, 30.0), (32, 1, 36.0)]
    assert result["cells"][0]["pretrain_ms_per_step"] == 33.0 and result["cells"][0]["repeats"] == 2
    assert "grid/dof 48x36 8 views seed 0" in result["not_run"]
    md = (out / "scaling.md").read_text()
    assert "Median over the repeats" in md and "Spread of the repeats" in md
    with pytest.raises(SystemExit, match="--repeats"):
        scaling.main(["--repeats", "0", "--out", str(out)])
