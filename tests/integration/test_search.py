"""Hyper-parameter search: the training app returns the all-in-focus PSNR (the mean over
``search.scenes``), so an Optuna sweep over it finishes and writes its best parameters."""

from __future__ import annotations

import os

import pytest
from omegaconf import OmegaConf

from dofnerf.config import compose, config_hash
from dofnerf.errors import ConfigError
from dofnerf.runs.objective import scene_config, search_scenes
from dofnerf.testing.cli import run_cli

pytestmark = pytest.mark.slow


def test_search_scenes_and_the_per_scene_configs():
    cfg = compose(["profile=smoke", "search.scenes=[proc-0,cards]"])
    assert search_scenes(cfg) == ["proc-0", "cards"]
    one = scene_config(cfg, "proc-0")
    assert one.data.scene == "proc-0" and one.search.scenes is None
    assert search_scenes(compose(["profile=smoke"])) is None
    with pytest.raises(ConfigError, match="search.scenes"):
        search_scenes(compose(["profile=smoke", "search.scenes=[]"]))
    # the search list is not part of a run's identity; the scene is
    assert config_hash(cfg) == config_hash(compose(["profile=smoke"]))


def test_an_optuna_search_of_eight_trials_writes_its_best_parameters(tmp_path):
    out_root = tmp_path / "runs"
    cmd = ["dofnerf.cli.train", "+sweep=search/lens", "profile=smoke", "hydra.sweeper.n_trials=8",
           "search.scenes=[proc-0]", f"output_root={out_root}", "threads=1", "trainer.enable_progress_bar=false",
           "hydra/job_logging=disabled"]
    proc = run_cli(*cmd, cwd=tmp_path, timeout=900, env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = OmegaConf.load(out_root / "sweeps" / "search" / "lens" / "optimization_results.yaml")
    assert set(results.best_params) == {"lens.lr", "lens.init_in_focus_max_radius_px"}
    assert 0.005 <= results.best_params["lens.lr"] <= 0.2
    trials = sorted((out_root / "sweeps" / "search" / "lens").rglob("metrics.json"))
    assert len(trials) == 8  # one trained cell per trial (each trial a different configuration)
    assert proc.stdout.count("mean PSNR over") == 0 and proc.stdout.count("done: dof on proc-0") == 8
    import json

    best = max(json.loads(p.read_text())["metrics"]["psnr"] for p in trials)
    assert results.best_value == pytest.approx(best)
