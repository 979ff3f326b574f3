"""Video frames for structure from motion: the sharpness score, the window choice, decoding errors and
dofnerf-colmap on an mp4."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from dofnerf.cli.colmap import main as colmap_main
from dofnerf.data.video import (
    extract_video_frames,
    grey,
    laplacian_variance,
    laplacian_variance_reference,
    sharpest_per_window,
)
from dofnerf.errors import USER_ERROR_EXIT_CODE, DataError


def test_laplacian_variance_matches_reference_and_drops_with_blur():
    rng = np.random.default_rng(0)
    image = rng.random((17, 23))
    assert laplacian_variance(image) == pytest.approx(laplacian_variance_reference(image), rel=1e-12)
    assert laplacian_variance(gaussian_filter(image, 1.5)) < 0.1 * laplacian_variance(image)
    assert laplacian_variance(np.full((5, 5), 0.3)) == 0.0


def test_sharpest_per_window():
    scores = np.array([1, 5, 2, 0, 9, 9, 3, 1, 2, 8])
    assert sharpest_per_window(scores, 3) == [1, 4, 9]  # windows [0,3) [3,6) [6,10); ties keep the first
    assert sharpest_per_window(scores, 20) == list(range(10))  # more wanted than there are: every frame
    assert sharpest_per_window(scores, 1) == [4]


def _write_video(path: Path, frames: list[np.ndarray], fps: int = 10) -> None:
    stack = np.stack([np.clip(f * 255, 0, 255).astype(np.uint8) for f in frames])
    iio.imwrite(path, stack, extension=".mp4", fps=fps, codec="libx264")


def test_extract_video_frames_picks_the_sharp_frame_of_each_window(tmp_path):
    rng = np.random.default_rng(1)
    sharp_at = [2, 4, 9]  # one sharp frame in each window of 4
    frames = []
    for i in range(12):
        image = gaussian_filter(rng.random((48, 64, 3)), (1.0, 1.0, 0))
        frames.append(image if i in sharp_at else gaussian_filter(image, (3.0, 3.0, 0)))
    _write_video(tmp_path / "walk.mp4", frames)
    chosen = extract_video_frames(tmp_path / "walk.mp4", tmp_path / "frames", 3)
    assert chosen == sharp_at
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == [f"frame_{i:05d}.png" for i in sharp_at]


def test_video_errors(tmp_path, capsys):
    (tmp_path / "broken.mp4").write_bytes(b"not a video at all")
    with pytest.raises(DataError, match="broken.mp4: cannot decode video"):
        extract_video_frames(tmp_path / "broken.mp4", tmp_path / "frames", 10)
    with pytest.raises(DataError, match="frames=2: expected at least 3"):
        extract_video_frames(tmp_path / "broken.mp4", tmp_path / "frames", 2)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert colmap_main([f"images={tmp_path / 'broken.mp4'}", f"out={tmp_path / 'out'}"]) == USER_ERROR_EXIT_CODE
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("dofnerf-colmap: error:") and "cannot decode video" in err[-1]
    assert (tmp_path / "broken.mp4").read_bytes() == b"not a video at all"
    assert not (tmp_path / "out" / "poses_bounds.npy").exists()
    assert [p for p in sorted(p.name for p in tmp_path.iterdir()) if p != "out"] == before


@pytest.mark.slow
def test_colmap_on_a_video(tmp_path, capsys):
    from tests.data.test_colmap import ground_truth_cameras, render_planes

    frames = []
    for c2w in ground_truth_cameras():  # each pose twice: sharp, then a blurred (motion-blur-like) copy
        image = render_planes(c2w)
        frames += [image, gaussian_filter(image, (2.0, 2.0, 0))]
    _write_video(tmp_path / "walk.mp4", frames)
    code = colmap_main([f"images={tmp_path / 'walk.mp4'}", f"out={tmp_path / 'scene'}", "frames=9",
                        "camera_model=SIMPLE_PINHOLE", "num_threads=1"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "[video] kept 9 of 18 frames" in err and "sequential matching" in err
    names = sorted(p.name for p in (tmp_path / "scene" / "images").iterdir())
    assert names == [f"frame_{2 * i:05d}.png" for i in range(9)]  # the sharp frame of every pair
    assert np.load(tmp_path / "scene" / "poses_bounds.npy").shape[0] >= 8
