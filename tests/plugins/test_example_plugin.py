"""The docs/plugins.md example plugin (plugins/dofnerf-example), installed by ``make test``: it is
discovered, composes through Hydra with its own profile file, passes the contract kit and trains."""

import importlib.metadata as md
import json
import os

import pytest

from dofnerf.config import compose, instantiate
from dofnerf.testing import check_backbone
from dofnerf.testing.cli import run_cli


def test_example_plugin_is_installed():
    # it ships in plugins/ and ``make test`` installs it: a missing one fails here instead of skipping
    md.distribution("dofnerf-example")


def test_composes_with_its_profile_and_passes_the_contract():
    cfg = compose(["backbone=example", "profile=smoke"])
    assert cfg.backbone._target_ == "dofnerf_example.model.TinyFieldBackbone"
    assert cfg.backbone.n_samples == 12 and cfg.backbone.width == 16  # backbone_profile/example_smoke.yaml
    assert compose(["backbone=example", "profile=cpu"]).backbone.n_samples == 48  # no example_cpu.yaml: defaults
    report = check_backbone(lambda si: instantiate(cfg.backbone, "backbone", scene_info=si), dof=True)
    assert report["param_groups"] == {"field": 6, "background": 1}


@pytest.mark.slow
def test_trains_through_the_cli(tmp_path):
    from dofnerf.testing.scene import write_plane_scene

    scene = write_plane_scene(tmp_path / "scene")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = run_cli("dofnerf.cli.train", "backbone=example", "profile=smoke", "data.kind=path", f"data.root={scene}",
                  f"output_root={tmp_path / 'runs'}", "trainer.enable_progress_bar=false", "threads=1",
                  timeout=120, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    metrics = json.loads(next((tmp_path / "runs").rglob("metrics.json")).read_text())
    assert metrics["status"] == "finished"
    assert "example" in json.dumps(metrics["identity"])
