"""End to end: ``dofnerf-train backbone=dsnerf profile=smoke data.sparse_points=groundtruth`` (the command,
as ``python -m dofnerf.cli.train``, forked from dofnerf.testing.cli's preloaded server)."""

import csv
import json
import math
import os

import pytest

from dofnerf.testing.cli import run_cli


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One scene cache for this module's runs (never the user's): the built-in scene is generated once."""
    return tmp_path_factory.mktemp("dsnerf-cache")


def train(args, tmp_path, cache, timeout=120, backbone="dsnerf"):
    env = dict(os.environ, OMP_NUM_THREADS="1", DOFNERF_CACHE=str(cache))
    return run_cli("dofnerf.cli.train", f"backbone={backbone}", "profile=smoke", f"output_root={tmp_path / 'runs'}",
                   "trainer.enable_progress_bar=false", "trainer.log_every_n_steps=1", "threads=1", *args,
                   timeout=timeout, env=env)


@pytest.fixture
def scene(tmp_path):
    from dofnerf.testing.scene import write_plane_scene

    return write_plane_scene(tmp_path / "scene")


def _check_run(out, tmp_path, coarse_expected=True):
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    metrics_files = list((tmp_path / "runs").rglob("metrics.json"))
    assert len(metrics_files) == 1
    metrics = json.loads(metrics_files[0].read_text())
    assert metrics["status"] == "finished" and math.isfinite(metrics["metrics"]["psnr"])
    csv_files = sorted((metrics_files[0].parent / "logs").rglob("metrics.csv"))
    assert csv_files, "no CSV log in the run folder"
    rows = [row for path in csv_files for row in csv.DictReader(open(path))]
    depth = [float(r["loss/depth"]) for r in rows if r.get("loss/depth")]
    coarse = [float(r["loss/depth_coarse"]) for r in rows if r.get("loss/depth_coarse")]
    assert len(depth) >= 6 and all(math.isfinite(v) and v > 0 for v in depth + coarse), (depth, coarse)
    assert bool(coarse) == coarse_expected  # the grid has no coarse network


@pytest.mark.slow
def test_smoke_train_on_a_folder_scene(scene, tmp_path, cache):
    out = train(["data.kind=path", f"data.root={scene}", "data.sparse_points=groundtruth"], tmp_path, cache)
    _check_run(out, tmp_path)


@pytest.mark.slow
def test_smoke_train_on_the_builtin_scene(tmp_path, cache):
    _check_run(train(["data.sparse_points=groundtruth"], tmp_path, cache, timeout=300), tmp_path)


@pytest.mark.slow
def test_smoke_train_the_grid_variant_on_the_builtin_scene_with_dof(tmp_path, cache):
    out = train(["data.sparse_points=groundtruth", "method=dof"], tmp_path, cache, timeout=300, backbone="dsgrid")
    _check_run(out, tmp_path, coarse_expected=False)


@pytest.mark.slow
def test_without_sparse_points_one_clear_error(scene, tmp_path, cache):
    out = train(["data.kind=path", f"data.root={scene}", "data.sparse_points=none"], tmp_path, cache)
    assert out.returncode == 2, out.stdout[-2000:] + out.stderr[-2000:]
    assert "Traceback" not in out.stderr
    assert "needs sparse depth" in out.stderr and "data.sparse_points=groundtruth" in out.stderr
