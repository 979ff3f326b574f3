"""One built-in sweep end to end: ``dofnerf-train +sweep=bench/tab6 profile=smoke`` (8 cells) as a
command, then ``dofnerf-report``; a second launch skips every finished cell; the rerun command the
report prints for a missing cell recreates exactly that cell."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from dofnerf.testing.cli import run_cli

pytestmark = pytest.mark.slow

TIMEOUT_S = 900


def _run(args, cwd):
    """``python -m *args`` (forked from the preloaded server: dofnerf.testing.cli)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", HYDRA_FULL_ERROR="1")
    return run_cli(*args, cwd=cwd, env=env, timeout=TIMEOUT_S)


def test_bench_tab6_smoke_sweep_and_report(tmp_path):
    out_root = tmp_path / "runs"
    sweep = ["dofnerf.cli.train", "+sweep=bench/tab6", "profile=smoke", f"output_root={out_root}",
             "threads=1", "trainer.enable_progress_bar=false"]
    first = _run(sweep, tmp_path)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    table_dir = out_root / "sweeps" / "bench" / "tab6"
    metrics = sorted(table_dir.rglob("metrics.json"))
    assert len(metrics) == 8, [str(p) for p in metrics]
    for path in metrics:
        data = json.loads(path.read_text())
        assert data["status"] == "finished" and data["identity"]["profile"] == "smoke"

    report = _run(["dofnerf.cli.report", f"sweep_dir={out_root / 'sweeps' / 'bench'}", "tables=6",
                   f"out={tmp_path / 'report'}"], tmp_path)
    assert report.returncode == 0, report.stderr[-3000:]
    md = (tmp_path / "report" / "tab6.md").read_text()
    assert "All cells finished." in md and "**" in md
    assert (tmp_path / "report" / "plots" / "tab6_psnr_vs_time.png").is_file()
    assert "| 6 | deep | grid |" in (tmp_path / "report" / "cost.md").read_text()  # the built-in tables run the grid

    again = _run(sweep, tmp_path)
    assert again.returncode == 0
    assert (again.stdout + again.stderr).count("already finished") == 8

    victim = next(p for p in metrics if "aperture_only" in str(p))
    victim.unlink()
    report = _run(["dofnerf.cli.report", f"sweep_dir={table_dir}", f"out={tmp_path / 'report2'}"], tmp_path)
    md = (tmp_path / "report2" / "tab6.md").read_text()
    assert "Missing or failed cells (1)" in md
    command = re.search(r"^  (cd .* && dofnerf-train .*)$", md, re.M).group(1)
    assert "+cell=aperture_only" in command
    rerun = subprocess.run(command + " trainer.enable_progress_bar=false", shell=True, capture_output=True,
                           text=True, timeout=TIMEOUT_S,
                           env=dict(os.environ, PATH=f"{Path(sys.executable).parent}:{os.environ['PATH']}"))
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert victim.is_file()
    assert (rerun.stdout + rerun.stderr).count("already finished") == 0
