"""The report on fixture metrics.json files: tables, bold, n/a, missing cells with rerun commands,
plots, cost and lens tables, and the CLI's user errors."""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import shutil
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from dofnerf.config import compose
from dofnerf.io import atomic_write_json
from dofnerf.report.build import build_report
from dofnerf.report.collect import expected_cells, read_multirun
from dofnerf.report.tables import fmt, load_reference, reference_path

REPO = Path(__file__).resolve().parents[2]


def _metrics(key, psnr, ssim, lpips, *, train_seconds=10.0, steps=100, render=0.5, lens=None, lens_search=None):
    method = "nerf" if key.row == "baseline" else "dof"
    config = {"train": {"batch_rays": 512, "patch_size": 24}, "method": {"dof": method == "dof"}}
    flags = {"both": (True, True), "aperture_only": (True, False), "focus_only": (False, True)}.get(key.row, (None, None))
    return {
        "schema": 1, "status": "finished",
        "identity": {"dataset": "builtin", "data_config": "builtin", "scene": key.scene, "train_mix": "alternate",
                     "backbone": key.backbone, "method": method, "lens_row": None, "learn_aperture": flags[0],
                     "learn_focus": flags[1], "profile": "smoke", "experiment": "bench/dof", "seed": 0},
        "metrics": {"psnr": psnr, "ssim": ssim, "lpips": lpips, "lpips_net": "alex",
                    "lpips_note": None if lpips is not None else "AlexNet weights not cached"},
        "config": config, "views": [], "steps": steps, "wall_seconds": train_seconds + 1,
        "train_seconds": train_seconds, "lens_search_seconds": lens_search,
        "timing_ms": {"pretrain_step_ms": 1.0, "joint_step_ms": 2.0, "scatter_overhead_ratio": 1.5},
        "render_seconds_per_image": render, "peak_memory_mb": 100.0, "device": "cpu (test)",
        "curve": [{"step": 0, "wall_seconds": 0.0, "psnr": 10.0}, {"step": steps, "wall_seconds": train_seconds, "psnr": psnr}],
        "lens": lens,
    }


@pytest.fixture(scope="module")
def tab6_layout(tmp_path_factory):
    """The launched bench/tab6 sweep's folder (its multirun.yaml) and its 8 expected cells, composed once
    per module (composing a cell takes a few tenths of a second); each test copies it."""
    out_root = tmp_path_factory.mktemp("tab6") / "runs"
    cfg = compose(["+sweep=bench/tab6", "profile=smoke", f"output_root={out_root}"])
    table_dir = Path(cfg.hydra.sweep.dir)
    table_dir.mkdir(parents=True)
    OmegaConf.save(cfg, table_dir / "multirun.yaml")  # what Hydra's sweeper writes
    return out_root, table_dir, expected_cells(read_multirun(table_dir / "multirun.yaml"), table_dir)


@pytest.fixture()
def tab6(tmp_path, tab6_layout):
    """A launched bench/tab6 sweep: 8 cells, 5 finished, 1 started without metrics.json, 2 not run."""
    template_root, template_dir, template_cells = tab6_layout
    table_dir = tmp_path / "runs" / template_dir.relative_to(template_root)
    shutil.copytree(template_dir, table_dir)
    cells = {c.key: dataclasses.replace(c, run_dir=table_dir / c.run_dir.relative_to(template_dir))
             for c in template_cells}
    assert len(cells) == 8
    by = {(k.scene, k.row): k for k in cells}
    lens = {"per_image": [{"index": 1, "kind": "f4_bak", "K": 7.0, "focus_disparity": 0.1, "K_true": 8.0,
                           "focus_disparity_true": 0.08, "K_rel_error": 0.125}],
            "summary": {"K_mean_rel_error": 0.125, "focus_order_ok": True}}
    fixtures = {
        ("deep", "baseline"): _metrics(by["deep", "baseline"], 20.0, 0.70, 0.30, train_seconds=10.0),
        ("deep", "both"): _metrics(by["deep", "both"], 22.5, 0.75, None, train_seconds=12.5, render=0.55, lens=lens,
                                   lens_search=1.5),
        ("deep", "aperture_only"): _metrics(by["deep", "aperture_only"], 21.0, 0.80, 0.20),
        ("deep", "focus_only"): _metrics(by["deep", "focus_only"], 19.0, 0.60, 0.40),
        ("highlights", "baseline"): _metrics(by["highlights", "baseline"], 18.0, 0.5, 0.4),
    }
    for (scene, row), metrics in fixtures.items():
        atomic_write_json(cells[by[scene, row]].run_dir / "metrics.json", metrics)
    (cells[by["highlights", "both"]].run_dir / ".hydra").mkdir(parents=True)  # started, never finished
    return tmp_path, table_dir, cells, by


def test_report_tables(tab6):
    tmp_path, table_dir, cells, by = tab6
    result = build_report(table_dir.parent, tmp_path / "report", tables=[6])
    md = (tmp_path / "report" / "tab6.md").read_text()
    # deep block: best PSNR (22.500) is "both", best SSIM (0.8000) and LPIPS (0.2000) are aperture_only
    deep_both = next(l for l in md.splitlines() if "| **22.500** |" in l)
    assert "| n/a |" in deep_both and "0.0000" not in deep_both  # null LPIPS is n/a, never 0
    assert "**0.8000**" in md and "**0.2000**" in md and "**20.000**" not in md
    assert "deep (room)" in md and "highlights (camera)" in md
    assert "27.279" in md and "**28.361**" in md  # the paper's room numbers, its best in bold
    assert "ΔPSNR" not in md  # bench scenes are not the paper's scenes: no difference
    assert "LPIPS n/a: AlexNet weights not cached" in md
    # 3 problems: highlights / aperture_only, focus_only not run; highlights / both started but failed
    assert "Missing or failed cells (3)" in md
    assert "highlights / ours, grid backbone: failed or interrupted" in md  # the built-in tables run the grid
    for row in ("aperture_only", "focus_only", "both"):
        command = cells[by["highlights", row]].command
        assert f"+cell={row}" in command and "data.scene=highlights" in command and "profile=smoke" in command
        assert "+sweep=bench/tab6" in command and command in md
    assert result.missing == 3
    tex = (tmp_path / "report" / "tab6.tex").read_text()
    assert "\\textbf{22.500}" in tex and "\\checkmark" in tex and "n/a" in tex and "\\begin{tabular}" in tex
    rows = list(csv.DictReader(io.StringIO((tmp_path / "report" / "tab6.csv").read_text())))
    assert len(rows) == 8
    deep_both_csv = next(r for r in rows if r["scene"] == "deep" and r["row"] == "both")
    assert deep_both_csv["lpips"] == "n/a" and deep_both_csv["psnr"] == "22.500" and deep_both_csv["paper_psnr"] == "28.361"
    missing = [r for r in rows if r["status"] == "missing"]
    assert len(missing) == 3 and all("dofnerf-train" in r["rerun"] for r in missing)


def test_report_plots_cost_and_lens(tab6):
    tmp_path, table_dir, _cells, _by = tab6
    build_report(table_dir, tmp_path / "report")
    out = tmp_path / "report"
    for name in ("plots/tab6_psnr_vs_time.png", "plots/backbone_grid_psnr_vs_time.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cost = (out / "cost.md").read_text()
    # deep: NeRF 10 s / 100 steps = 100 ms, DoF 125 ms: +25.0%; render 0.5 vs 0.55 s: +10.0%
    assert "| 6 | deep | grid | 100.00 | 125.00 | +25.0 |" in cost and "+10.0" in cost
    # the lens search alone (1.5 s = 15 ms of each of the 100 steps) and the overhead without it; rays per
    # step of NeRF (train.batch_rays) against DoF-NeRF's joint step (patch_size ** 2)
    assert "| +25.0 | 1.50 | +10.0 | 512 | 576 | no |" in cost  # so the overhead is not like with like
    assert '"equal rays/step"' in cost
    assert "57.9 ms/step" in cost  # the paper's 6h26min / 400k
    lens = (out / "lens.md").read_text()
    assert "| 6 | deep | both | grid | 1 | 0.125 | 0.0200 | yes |" in lens
    assert "tab6.md" in (out / "index.md").read_text()


def test_finished_sweep_has_no_problems(tab6):
    tmp_path, table_dir, cells, by = tab6
    for key, cell in cells.items():
        if not (cell.run_dir / "metrics.json").exists():
            atomic_write_json(cell.run_dir / "metrics.json", _metrics(key, 15.0, 0.5, 0.5))
    md = (build_report(table_dir, tmp_path / "r2").out_dir / "tab6.md").read_text()
    assert "All cells finished." in md and "Missing" not in md


def test_unlaunched_tables_are_listed(tab6):
    tmp_path, table_dir, _cells, _by = tab6
    result = build_report(table_dir.parent, tmp_path / "r3", tables=[3, 6])
    tab3 = (result.out_dir / "tab3.md").read_text()
    assert "Missing or failed cells (4)" in tab3 and "not run" in tab3
    assert "+sweep=bench/tab3" in tab3 and "profile=smoke" in tab3  # the sibling table's overrides


#: Where the authoritative transcription of the paper's tables lives, outside the package: the file
#: that $DOFNERF_PAPER_TABLES names, else ``shared/paper/tables.csv`` in or beside the checkout.
TABLES_ENV = "DOFNERF_PAPER_TABLES"
TABLES_CANDIDATES = (REPO / "shared" / "paper" / "tables.csv", REPO.parent / "shared" / "paper" / "tables.csv")


def authoritative_tables() -> Path:
    """The authoritative tables file. A ``$DOFNERF_PAPER_TABLES`` that names no file fails; without the
    variable and without a ``shared/`` folder in or beside the checkout (a clean clone elsewhere) the
    comparison is skipped with a reason that names where it looked (reported, never a silent pass)."""
    if os.environ.get(TABLES_ENV):
        path = Path(os.environ[TABLES_ENV])
        assert path.is_file(), f"${TABLES_ENV}={path}: not a file"
        return path
    for path in TABLES_CANDIDATES:
        if path.is_file():
            return path
    pytest.skip(f"the authoritative paper tables are not on this machine: looked for "
                f"{', '.join(map(str, TABLES_CANDIDATES))}; set ${TABLES_ENV} to the file to compare")


def test_reference_equals_the_authoritative_tables():
    assert reference_path().read_bytes() == authoritative_tables().read_bytes()


def test_authoritative_tables_check_fails_when_the_file_is_missing(tmp_path, monkeypatch):
    monkeypatch.setenv(TABLES_ENV, str(tmp_path / "absent.csv"))
    with pytest.raises(AssertionError, match="not a file"):
        authoritative_tables()


def test_fmt_never_turns_missing_into_zero():
    assert fmt(None, "lpips", missing="n/a") == "n/a"
    assert fmt(0.0, "lpips") == "0.0000"
    assert fmt(0.12345, "psnr", signed=True) == "+0.123"


def test_cli_user_errors_exit_2(tmp_path, capsys):
    from dofnerf.cli.report import run

    for argv in ([f"sweep_dir={tmp_path / 'nope'}"], [], ["bogus=1"], [f"sweep_dir={tmp_path}", "tables=x"],
                 [f"sweep_dir={tmp_path}", "tables=7"]):
        with pytest.raises(SystemExit) as exc:
            run(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and "\n" not in err


def test_bad_metrics_json_is_a_failed_cell(tab6):
    tmp_path, table_dir, cells, by = tab6
    (cells[by["highlights", "focus_only"]].run_dir).mkdir(parents=True, exist_ok=True)
    (cells[by["highlights", "focus_only"]].run_dir / "metrics.json").write_text("{not json")
    md = (build_report(table_dir, tmp_path / "r4").out_dir / "tab6.md").read_text()
    assert "failed (unreadable" in md


def test_tables_cli_arguments(capsys):
    from dofnerf.cli.tables import _split, run

    tables, passthrough, root = _split(["tables=3,6", "profile=smoke", "output_root=/tmp/x"])
    assert tables == [3, 6] and passthrough == ["profile=smoke", "output_root=/tmp/x"] and root == "/tmp/x"
    assert _split([])[0] == [2, 3, 4, 5, 6] and _split([])[2] == "runs"
    for argv in (["tables=9"], ["+sweep=paper/tab2"], ["profile"]):
        with pytest.raises(SystemExit) as exc:
            run(argv)
        assert exc.value.code == 2 and capsys.readouterr().err.startswith("error: ")


def test_cells_that_differ_only_in_a_plain_key_are_separate_rows(tmp_path):
    """A table sweep with an extra swept key: one row per configuration, labelled by the key that tells
    them apart, and the table lists the keys that vary between its cells."""
    out_root = tmp_path / "runs"
    task = ["+sweep=bench/tab3", "profile=smoke", f"output_root={out_root}", "data.scene=cards"]
    cfg = compose(task)
    table_dir = Path(cfg.hydra.sweep.dir)
    table_dir.mkdir(parents=True)
    record = OmegaConf.to_container(cfg, resolve=False)
    record["hydra"]["overrides"]["task"].append("train.lr=1e-3,5e-3")  # as Hydra records a swept key
    OmegaConf.save(OmegaConf.create(record), table_dir / "multirun.yaml")
    cells = expected_cells(read_multirun(table_dir / "multirun.yaml"), table_dir)
    assert len(cells) == 4 and len({c.run_dir for c in cells}) == 4 and len({c.config_hash for c in cells}) == 4
    assert {c.key.variant for c in cells} == {"train.lr=0.001", "train.lr=0.005"}
    for number, cell in enumerate(cells):
        metrics = _metrics(cell.key, 20.0 + number, 0.5, None)
        metrics["identity"]["config_hash"] = cell.config_hash
        metrics["config"] = cell.config
        atomic_write_json(cell.run_dir / "metrics.json", metrics)
    md = (build_report(table_dir, tmp_path / "report").out_dir / "tab3.md").read_text()
    assert "All cells finished." in md and "two finished runs" not in md
    for value in ("0.001", "0.005"):
        assert f"| ours [train.lr={value}] |" in md and f"Grid [train.lr={value}]" in md
    assert "Keys that vary between cells:" in md and "train.lr" in md
    assert md.count("Mean gain of both") == 1 and "2 scene(s)" in md  # one gain per configuration


def test_equal_rays_needs_every_step_alike():
    from dofnerf.report.cost import equal_rays

    assert equal_rays(576, 576, 576) == "yes"
    assert equal_rays(512, 512, 576) == "no" and equal_rays(576, 512, 576) == "no"
    assert equal_rays(None, 576, 576) is None
