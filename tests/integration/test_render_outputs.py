"""dofnerf-render outputs on a smoke run: spiral video and its camera path (re-rendered identically),
a chosen image's lens, focus on a pixel, raw depth (npy / 16-bit PNG), the coloured point cloud."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from dofnerf.cli.render import pixel_override
from dofnerf.config import compose
from dofnerf.data.llff_format import decode_poses_bounds
from dofnerf.errors import ConfigError
from dofnerf.io import read_ply
from dofnerf.render import depth_to_png16, render_run
from dofnerf.runs.load import load_run
from dofnerf.runs.run import train_run
from tests.integration.conftest import smoke_overrides


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("render-run")
    metrics = train_run(compose(smoke_overrides(tmp)))
    return Path(metrics["identity"]["run_dir"])


def _render(run_dir: Path, out: Path, *overrides: str) -> Path:
    return render_run(compose([f"run_dir={run_dir}", f"out={out}", "sweeps=[]", *overrides], config_name="render"))


@pytest.mark.slow  # renders a trained run (the module's fixture)
def test_spiral_video_and_camera_path_round_trip(run_dir, tmp_path):
    out = _render(run_dir, tmp_path / "spiral", "path=spiral", "frames=4")
    assert (out / "path_aif.mp4").stat().st_size > 0 and (out / "path_dof.mp4").stat().st_size > 0
    assert len(list(iio.imiter(out / "path_aif.mp4"))) == 4
    path = json.loads((out / "camera_path.json").read_text())
    assert len(path["poses"]) == 4
    again = _render(run_dir, tmp_path / "again", "path=camera_path", f"camera_path={out / 'camera_path.json'}")
    for i in range(4):  # the written poses (dataset frame) come back to the same working poses
        a = iio.imread(out / f"spiral_{i:03d}_aif.png").astype(int)
        b = iio.imread(again / f"camera_path_{i:03d}_aif.png").astype(int)
        assert np.abs(a - b).max() <= 1
    (tmp_path / "bad.json").write_text('{"poses": [[1, 2, 3]]}')
    with pytest.raises(ConfigError, match="camera_path=.*bad.json: expected"):
        _render(run_dir, tmp_path / "x", "path=camera_path", f"camera_path={tmp_path / 'bad.json'}")


@pytest.mark.slow  # renders a trained run (the module's fixture)
def test_depth_points_and_focus_at(run_dir, tmp_path):
    out = _render(run_dir, tmp_path / "r", "depth=npy", "point_cloud=true", "point_stride=2", "views=[0]",
                  "focus_at=[5,7]")
    depth = np.load(out / "view_000_depth.npy")
    assert depth.shape == (24, 32) and np.isfinite(depth).any()
    lens = json.loads((out / "lens.json").read_text())
    # the focus is the rendered depth at pixel (x=5, y=7)
    assert 1.0 / lens["focus_disparity_per_view"]["view_000"] == pytest.approx(float(depth[7, 5]), rel=1e-4)
    # the point cloud lies in poses_bounds.npy's frame: each point projects back onto its pixel of view 0
    cloud = read_ply(out / "points.ply")
    assert cloud["xyz"].shape[0] > 0 and cloud["rgb"].shape == cloud["xyz"].shape
    _, scene, _ = load_run(str(run_dir), None, device="cpu")
    c2w, hwf, _ = decode_poses_bounds(np.load(Path(scene.root) / "poses_bounds.npy"))
    rot, centre = c2w[0, :, :3], c2w[0, :, 3]
    cam = (cloud["xyz"] - centre) @ rot  # camera coordinates (OpenGL: x right, y up, z backwards)
    focal = scene.focal_px
    x = focal * cam[:, 0] / -cam[:, 2] + scene.width / 2 - 0.5
    y = -focal * cam[:, 1] / -cam[:, 2] + scene.height / 2 - 0.5
    assert np.abs(x - np.round(x)).max() < 1e-3 and np.abs(y - np.round(y)).max() < 1e-3
    assert (np.round(x) % 2 == 0).all() and (np.round(y) % 2 == 0).all()  # stride 2
    # depth along the axis agrees with the npy depth at those pixels
    np.testing.assert_allclose(-cam[:, 2], depth[np.round(y).astype(int), np.round(x).astype(int)], rtol=1e-4)
    with pytest.raises(ConfigError, match="focus_at=99,7: outside"):
        _render(run_dir, tmp_path / "x", "views=[0]", "focus_at=[99,7]")


@pytest.mark.slow  # renders a trained run (the module's fixture)
def test_png16_depth_and_its_scale(run_dir, tmp_path):
    out = _render(run_dir, tmp_path / "p", "depth=png16", "views=[0]")
    values = iio.imread(out / "view_000_depth.png")
    assert values.dtype == np.uint16
    scale = json.loads((out / "depth_scale.json").read_text())["scale"]["view_000"]
    npy = np.load(_render(run_dir, tmp_path / "n", "depth=npy", "views=[0]") / "view_000_depth.npy")
    ok = values > 0
    np.testing.assert_allclose(values[ok] * scale, npy[ok], atol=scale)
    depth = np.array([[1.0, np.inf], [2.0, 0.5]])
    png, s = depth_to_png16(depth)
    assert png[0, 1] == 0 and png[1, 0] == 65535 and s == pytest.approx(2.0 / 65535)


@pytest.mark.slow  # renders a trained run (the module's fixture)
def test_lens_of_a_training_image(run_dir, tmp_path):
    metrics = json.loads((run_dir / "metrics.json").read_text())
    row = metrics["lens"]["per_image"][0]
    out = _render(run_dir, tmp_path / "l", f"lens_of={row['index']}", "views=[0]")
    lens = json.loads((out / "lens.json").read_text())
    assert lens["K"] == pytest.approx(row["K"], rel=1e-5) and lens["focus_disparity"] == pytest.approx(row["focus_disparity"], rel=1e-5)
    with pytest.raises(ConfigError, match="lens_of=0: expected a training image index"):
        _render(run_dir, tmp_path / "x", "lens_of=0", "views=[0]")


def test_focus_at_command_line_form():
    assert pixel_override(["focus_at=120,80", "blades=6"]) == ["focus_at=[120,80]", "blades=6"]
    assert pixel_override(["focus_at=[1,2]"]) == ["focus_at=[1,2]"]
