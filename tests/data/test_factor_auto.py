"""data.factor=auto (a factor that keeps the decoded images within a memory budget), the streaming
resize, and data=path's config messages."""

from __future__ import annotations

import numpy as np
import pytest

from dofnerf.config.compose import compose
from dofnerf.config.validate import validate_train_config
from dofnerf.data.from_config import load_scene_from_config
from dofnerf.data.llff import BYTES_PER_PIXEL, auto_factor, image_sets, resolve_factor
from dofnerf.data.llff_format import encode_poses_bounds
from dofnerf.errors import ConfigError, DataError
from dofnerf.io import write_png
from dofnerf.testing.cli import run_cli


def test_auto_factor_is_the_smallest_that_fits():
    # 100 photos of 4000 x 3000, two image sets: 28.8 GB at factor 1
    budget_mb = 2048
    f = auto_factor(3000, 4000, 100, 2, budget_mb)
    size = lambda k: 100 * 2 * (3000 // k) * (4000 // k) * BYTES_PER_PIXEL  # noqa: E731
    assert size(f) <= budget_mb * 2**20 < size(f - 1)
    assert auto_factor(48, 64, 3, 2, 1.0) == 1  # small images: full size
    with pytest.raises(DataError, match="do not fit even at factor 64"):
        auto_factor(3000, 4000, 100, 2, 1e-6)
    with pytest.raises(DataError, match="max_image_memory_mb=0"):
        auto_factor(30, 40, 1, 1, 0)
    assert image_sets("triplet") == 4 and image_sets("llff") == 2 and image_sets("llff", "sharp") == 3


def _scene(folder, n=4, h=40, w=60):
    (folder / "images").mkdir(parents=True)
    rng = np.random.default_rng(0)
    c2w = np.stack([np.concatenate([np.eye(3), [[0.1 * i], [0.0], [0.0]]], axis=1) for i in range(n)])
    np.save(folder / "poses_bounds.npy", encode_poses_bounds(c2w, h, w, 50.0, np.tile([1.0, 5.0], (n, 1))))
    for i in range(n):
        write_png(folder / "images" / f"{i:03d}.png", rng.random((h, w, 3)))
    return folder


def test_factor_auto_loads_within_the_budget(tmp_path, monkeypatch):
    monkeypatch.setenv("DOFNERF_CACHE", str(tmp_path / "cache"))
    root = _scene(tmp_path / "s")
    full = 4 * 2 * 40 * 60 * BYTES_PER_PIXEL / 2**20  # MiB at factor 1
    budget = full / 4 * 1.01  # just over a quarter: factor 2
    assert resolve_factor(root, "auto", "llff", budget) == 2
    cfg = {"kind": "path", "root": str(root), "scene": "s", "layout": "llff", "factor": "auto",
           "max_image_memory_mb": budget, "holdout": 2, "train_mix": "f11", "ndc": True}
    scene = load_scene_from_config(cfg)
    assert (scene.height, scene.width) == (20, 30) and scene.focal_px == pytest.approx(25.0)
    assert scene.images.numel() * 4 * 2 <= budget * 2**20
    assert (root / "images_2").is_dir()  # resized once, reused by the next load
    assert resolve_factor(root, 3, "llff", budget) == 3


@pytest.mark.slow
def test_data_path_without_root_is_one_message(tmp_path):
    cfg = compose(["data=path", "profile=smoke"])
    assert cfg.data.factor == "auto" and cfg.data.photos_sharp is False
    with pytest.raises(ConfigError, match="data.root is not set: data=path needs the scene folder"):
        validate_train_config(cfg)
    cfg = compose(["data=path", "profile=smoke", "data.factor=0", f"data.root={tmp_path}"])
    with pytest.raises(ConfigError, match="data.factor"):
        validate_train_config(cfg)
    run = run_cli("dofnerf.cli.train", "data=path", "profile=smoke", "threads=1", f"output_root={tmp_path / 'runs'}",
                  cwd=tmp_path)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and lines == [lines[-1]] and "data.root is not set" in lines[-1]
    assert "Traceback" not in run.stderr and "MissingMandatoryValue" not in run.stderr


def test_sharp_every_and_reference(tmp_path, monkeypatch):
    monkeypatch.setenv("DOFNERF_CACHE", str(tmp_path / "cache"))
    root = _scene(tmp_path / "s", n=6)
    base = {"kind": "path", "root": str(root), "scene": "s", "layout": "llff", "factor": 1, "holdout": 8,
            "train_mix": "f11", "ndc": True}
    blurry = load_scene_from_config({**base, "photos_sharp": False})
    assert blurry.extras["reference"] == {"sharp": False, "source": "photos"}
    every = load_scene_from_config({**base, "sharp_every": 3})
    assert every.extras["reference"]["sharp"] and every.test_ids.tolist() == [0, 3]
    with pytest.raises(ConfigError, match="two ways"):
        load_scene_from_config({**base, "sharp_every": 3, "aif_folder": "images"})
    aif = load_scene_from_config({**base, "aif_folder": "images", "photos_sharp": False})
    assert aif.extras["reference"] == {"sharp": True, "source": "aif_folder"}
