"""An interrupted sweep, rerun with the same command, finishes the missing cells only.

A cell is finished when its ``metrics.json`` exists (written atomically, last); ``train_run`` skips such
a cell with "<run dir>: already finished" and resumes any other cell from its ``last.ckpt``. Two ways a
sweep is left incomplete are tried: cells whose results were lost after a full pass (one cell without
metrics.json but with its checkpoints, one cell folder deleted), and a sweep process SIGKILLed while it
trains its second cell.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from dofnerf.testing.cli import run_cli, start_cli

pytestmark = pytest.mark.slow

SWEEP_TIMEOUT_S = 600


def _sweep_cmd(out_root: Path, *params: str) -> list[str]:
    """The module and arguments of ``python -m dofnerf.cli.train -m ...`` (run with dofnerf.testing.cli)."""
    return ["dofnerf.cli.train", "-m", *params, "profile=smoke", f"output_root={out_root}",
            "threads=1", "trainer.enable_progress_bar=false", "hydra/job_logging=disabled"]


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    env["OMP_NUM_THREADS"] = "1"
    return env


def _cell(out_root: Path, method: str, seed: int) -> Path:
    """Run folder of one cell (hydra.sweep.dir / run_name of conf/train.yaml, the config hash included)."""
    from dofnerf.config import config_hash, compose

    cfg = compose([f"method={method}", f"seed={seed}", "profile=smoke", f"output_root={out_root}", "threads=1",
                   "trainer.enable_progress_bar=false"])
    name = f"{method}-nerf-learn_both-smoke-s{seed}-h{config_hash(cfg)[:8]}"
    return out_root / "multirun" / "builtin-cards" / name


def _run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    proc = run_cli(*cmd, env=_env(), cwd=cwd, timeout=SWEEP_TIMEOUT_S)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    return proc


def test_rerun_finishes_only_the_cells_without_metrics(tmp_path):
    out_root = tmp_path / "runs"
    cmd = _sweep_cmd(out_root, "method=nerf,dof", "seed=0,1")
    cells = {(m, s): _cell(out_root, m, s) for m in ("nerf", "dof") for s in (0, 1)}
    _run(cmd, tmp_path)
    for path in cells.values():
        assert json.loads((path / "metrics.json").read_text())["status"] == "finished", path
    kept = [cells["nerf", 0], cells["dof", 1]]
    mtimes = {p: (p / "metrics.json").stat().st_mtime_ns for p in kept}
    ckpt_mtimes = {p: (p / "checkpoints" / "last.ckpt").stat().st_mtime_ns for p in kept}

    no_metrics = cells["dof", 0]  # trained, checkpointed, killed before metrics.json
    (no_metrics / "metrics.json").unlink()
    deleted = cells["nerf", 1]  # the whole cell lost
    shutil.rmtree(deleted)

    again = _run(cmd, tmp_path)
    text = again.stdout + again.stderr
    assert text.count("already finished") == len(kept), text[-3000:]
    for path in kept:
        assert f"{path}: already finished" in text
        assert (path / "metrics.json").stat().st_mtime_ns == mtimes[path]  # not rewritten
        assert (path / "checkpoints" / "last.ckpt").stat().st_mtime_ns == ckpt_mtimes[path]  # not retrained
    assert f"resuming from {no_metrics / 'checkpoints' / 'last.ckpt'}" in text
    assert text.count("resuming from") == 1  # the deleted cell started from scratch
    for path in (no_metrics, deleted):
        metrics = json.loads((path / "metrics.json").read_text())
        assert metrics["status"] == "finished" and metrics["steps"] == 12
    # a training session opens a CSV log folder logs/csv-<n>: none for the finished cells, a second one for
    # the resumed cell, a first one for the recreated cell
    sessions = {p: sorted(x.name for x in (p / "logs").glob("csv-*")) for p in cells.values()}
    assert all(sessions[p] == ["csv-0"] for p in kept), sessions
    assert sessions[no_metrics] == ["csv-0", "csv-1"] and sessions[deleted] == ["csv-0"], sessions


def test_sweep_killed_mid_cell_then_rerun(tmp_path):
    out_root = tmp_path / "runs"
    cmd = _sweep_cmd(out_root, "method=nerf,dof")
    first, second = _cell(out_root, "nerf", 0), _cell(out_root, "dof", 0)
    proc = start_cli(*cmd, env=_env(), cwd=tmp_path)
    deadline = time.time() + SWEEP_TIMEOUT_S
    while time.time() < deadline and proc.poll() is None and not (first / "metrics.json").is_file():
        time.sleep(0.05)
    # the first cell is done; let the second one start training, then kill the sweep
    while time.time() < deadline and proc.poll() is None and not (second / "checkpoints" / "last.ckpt").is_file():
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep finished before it could be interrupted"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (first / "metrics.json").is_file() and not (second / "metrics.json").exists()
    mtime = (first / "metrics.json").stat().st_mtime_ns

    again = _run(cmd, tmp_path)
    text = again.stdout + again.stderr
    assert f"{first}: already finished" in text and text.count("already finished") == 1
    assert (first / "metrics.json").stat().st_mtime_ns == mtime
    assert f"resuming from {second / 'checkpoints' / 'last.ckpt'}" in text  # no more than a checkpoint lost
    metrics = json.loads((second / "metrics.json").read_text())
    assert metrics["status"] == "finished" and metrics["steps"] == 12
