"""The prepared GPU check (benchmarks/gpu_check.sh): its dry mode on the CPU writes every key, its
correctness step can fail, and without a GPU it stops with one message."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from benchmarks import gpu_check

REPO = Path(__file__).resolve().parents[2]
TOP_KEYS = {"schema", "mode", "date", "machine", "sizes", "time_budget_seconds", "step_seconds", "errors",
            "scatter_correctness", "scatter_timing", "training", "amp_step", "peak_memory_mb",
            "peak_memory_kind", "targets", "wall_seconds", "complete"}
RUN_KEYS = {"backbone", "method", "pretrain_steps_per_s", "joint_steps_per_s", "scatter_overhead_ratio",
            "peak_memory_mb", "render_seconds_per_image", "psnr"}


def test_without_gpu_and_without_dry_one_message_and_no_files(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert gpu_check.main(["--out", str(tmp_path / "out")]) == gpu_check.NO_DEVICE_EXIT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no CUDA device") and "--dry" in err[0]
    assert not (tmp_path / "out").exists()


def test_correctness_step_fails_for_a_wrong_scatter(monkeypatch):
    """A scatter off by 1e-4 relative (ten times the tolerance) must fail; the real op passes."""
    case = gpu_check.correctness_cases()[0]
    assert gpu_check.check_scatter_case(case, "cpu")["pass"]
    real = gpu_check.scatter_defocus
    monkeypatch.setattr(gpu_check, "scatter_defocus", lambda *a, **k: real(*a, **k) * (1 + 1e-4))
    row = gpu_check.check_scatter_case(case, "cpu")
    assert not row["pass"] and row["value_rel_err"] > gpu_check.VALUE_REL_TOL


def test_hard_inputs_hit_the_integer_window_edges():
    rad, S = gpu_check.make_inputs(next(c for c in gpu_check.correctness_cases() if c["name"] == "integer_radii"))
    frac = (S.abs() - S.abs().round()).abs()
    assert (frac == 0).any() and ((frac > 0) & (frac < 1e-5)).any()
    black = gpu_check.make_inputs(next(c for c in gpu_check.correctness_cases() if c["kind"] == "black"))[0]
    assert (black == 0).any()


@pytest.mark.slow
def test_dry_run_through_the_shell_script_writes_every_key(tmp_path):
    out = tmp_path / "check"
    env = {**os.environ, "PYTHON": sys.executable, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(["bash", str(REPO / "benchmarks" / "gpu_check.sh"), "--dry", "--threads", "1",
                           "--out", str(out)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / "gpu_check.json").read_text())
    assert TOP_KEYS <= set(result) and result["mode"] == "dry" and result["complete"] is True
    assert result["errors"] == {}
    sc = result["scatter_correctness"]
    assert sc["passed"] and sc["max_value_rel_err"] <= gpu_check.VALUE_REL_TOL
    assert len(sc["cases"]) == len(gpu_check.correctness_cases())
    assert [r["max_r"] for r in result["scatter_timing"]["rows"]] == [5, 10, 20]
    assert all(r["fwd_ms"] > 0 and r["fwd_bwd_ms"] > 0 for r in result["scatter_timing"]["rows"])
    runs = result["training"]["runs"]
    assert set(runs) == {"nerf_nerf", "nerf_dof", "grid_nerf", "grid_dof"}
    for name, run in runs.items():
        assert RUN_KEYS <= set(run)
        assert run["pretrain_steps_per_s"] > 0
        # DoF runs have a joint phase with the in-run scatter probe; plain NeRF runs have neither
        assert (run["scatter_overhead_ratio"] is not None) == name.endswith("_dof")
    assert result["amp_step"]["finite"] is True and result["amp_step"]["steps"] == result["sizes"]["amp_steps"]
    assert result["peak_memory_mb"] > 0
    # GPU-only targets cannot be judged on the CPU: null, not a pass
    assert result["targets"]["scatter_504x378_r10_fwd_bwd_under_5ms"] is None
    assert result["targets"]["dof_overhead_at_most_5_percent"] is None
    summary = (out / "gpu_check.md").read_text()
    assert "GPU check (dry)" in summary and "| grid | dof |" in summary
