"""Sweeps through hydra-submitit-launcher's local executor (``launcher=submitit_local``), the code path
of ``launcher=submitit`` on SLURM (submission, pickled job, result): the config composes to the local
launcher, and (slow) a 2-cell smoke sweep runs end to end with its logs under ``.submitit/``."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from dofnerf.config import compose

TIMEOUT_S = 1500


def test_submitit_local_launcher_composes():
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    cfg = compose(["launcher=submitit_local", "profile=smoke"])
    assert cfg.hydra.launcher._target_.endswith("submitit_launcher.LocalLauncher")
    assert cfg.hydra.launcher.gpus_per_node == 0 and cfg.hydra.launcher.cpus_per_task == 1
    assert cfg.threads == 1
    assert cfg.hydra.launcher.submitit_folder.endswith(".submitit/%j")


@pytest.mark.slow
def test_two_cell_smoke_sweep_through_submitit_local(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    out = tmp_path / "runs"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-m", "dofnerf.cli.train", "-m", "launcher=submitit_local", "profile=smoke",
         "method=nerf,dof", f"output_root={out}", "trainer.enable_progress_bar=false"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Submitit 'local' sweep output dir" in proc.stdout + proc.stderr
    sweep = out / "multirun"
    metrics = sorted(sweep.glob("builtin-cards/*/metrics.json"))
    assert [p.parent.name.split("-")[0] for p in metrics] == ["dof", "nerf"]
    for path in metrics:
        record = json.loads(path.read_text())
        assert record["status"] == "finished" and record["steps"] == 12 and record["threads"] == 1
    # one submitit job per cell, each with its log (the run's own output) and its pickled result
    jobs = [d for d in (sweep / ".submitit").iterdir() if d.is_dir() and (d / f"{d.name}_0_result.pkl").is_file()]
    assert len(jobs) == 2
    logs = "".join((d / f"{d.name}_0_log.out").read_text() for d in jobs)
    assert logs.count("done: ") == 2 and logs.count("Job completed successfully") >= 2
