"""Every bad-input case stops with one DataError naming the file or value; the data is never modified."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dofnerf.data.llff import load_scene
from dofnerf.data.llff_format import encode_poses_bounds
from dofnerf.errors import DataError
from dofnerf.io import write_png

from . import fixture_bounds, fixture_poses, tree_hash, write_scene


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DOFNERF_CACHE", str(tmp_path / "cache"))


@pytest.fixture
def scene_dir(tmp_path) -> Path:
    write_scene(tmp_path / "s", n=4)
    return tmp_path / "s"


def _expect(root: Path, match: str, **kwargs) -> DataError:
    """load_scene must raise one DataError matching ``match`` and leave the folder untouched."""
    before = tree_hash(root) if root.exists() else None
    with pytest.raises(DataError, match=match) as info:
        load_scene(root, **kwargs)
    message = str(info.value)
    assert "\n" not in message and message
    if before is not None:
        assert tree_hash(root) == before
    return info.value


def _edit_poses(root: Path, edit) -> None:
    array = np.load(root / "poses_bounds.npy")
    np.save(root / "poses_bounds.npy", edit(array.copy()))


def test_missing_poses_bounds(scene_dir):
    (scene_dir / "poses_bounds.npy").unlink()
    _expect(scene_dir, r"poses_bounds\.npy: file not found", holdout=2)


def test_truncated_poses_bounds(scene_dir):
    path = scene_dir / "poses_bounds.npy"
    path.write_bytes(path.read_bytes()[:150])
    _expect(scene_dir, r"poses_bounds\.npy: cannot read", holdout=2)


def test_garbage_poses_bounds(scene_dir):
    (scene_dir / "poses_bounds.npy").write_bytes(b"not a numpy file at all")
    _expect(scene_dir, r"poses_bounds\.npy: cannot read", holdout=2)


def test_wrong_column_count(scene_dir):
    _edit_poses(scene_dir, lambda a: a[:, :15])
    _expect(scene_dir, r"shape \(4, 15\); expected \(N, 17\)", holdout=2)


def test_row_count_differs_from_images(scene_dir):
    _edit_poses(scene_dir, lambda a: a[:3])
    _expect(scene_dir, r"3 rows but 4 images in .*f11; expected one row per image", holdout=2)


def _set(a, row, col, value):
    a[row, col] = value
    return a


def test_nan_in_pose(scene_dir):
    _edit_poses(scene_dir, lambda a: _set(a, 2, 3, np.nan))
    _expect(scene_dir, r"row 2 column 3 \(pose\) is nan; expected finite", holdout=2)


def test_inf_in_bounds(scene_dir):
    _edit_poses(scene_dir, lambda a: _set(a, 1, 16, np.inf))
    _expect(scene_dir, r"row 1 column 16 \(bounds\) is inf", holdout=2)


@pytest.mark.parametrize("value", [0.0, -1.0])
def test_non_positive_bounds(scene_dir, value):
    _edit_poses(scene_dir, lambda a: _set(a, 3, 15, value))
    _expect(scene_dir, r"row 3 has bounds near=.*expected positive depth bounds", holdout=2)


def test_near_not_below_far(scene_dir):
    _edit_poses(scene_dir, lambda a: _set(a, 0, 15, a[0, 16] + 1))
    _expect(scene_dir, r"row 0 .* expected near < far", holdout=2)


def test_non_orthonormal_rotation(scene_dir):
    _edit_poses(scene_dir, lambda a: _set(a, 1, 0, 3.0))
    _expect(scene_dir, r"row 1 has a rotation that is not orthonormal", holdout=2)


def test_tiny_bounds_overflow_on_rescale(tmp_path):
    root = tmp_path / "s"
    write_scene(root, n=3, layout="llff")
    poses = fixture_poses(3)
    poses[:, :, 3] *= 1e300
    np.save(root / "poses_bounds.npy", encode_poses_bounds(poses, 24, 32, 30.0, np.tile([[1e-300, 1.0]], (3, 1))))
    _expect(root, r"rescal", layout="llff", holdout=2)


def test_corrupt_image(scene_dir):
    (scene_dir / "images" / "f4_obj" / "002.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    _expect(scene_dir, r"f4_obj/002\.png: cannot read image", holdout=2)


def test_mixed_resolutions(scene_dir):
    write_png(scene_dir / "images" / "f4_bak" / "003.png", np.zeros((10, 12, 3), np.uint8))
    _expect(scene_dir, r"f4_bak/003\.png: size 12x10 differs from 000\.png \(32x24\)", holdout=2)


def test_triplet_folders_of_unequal_length(scene_dir):
    (scene_dir / "images" / "f4_bak" / "003.png").unlink()
    _expect(scene_dir, r"unequal lengths \{'f11': 4, 'f4_obj': 4, 'f4_bak': 3\}", holdout=2)


def test_missing_triplet_folder(scene_dir):
    shutil.rmtree(scene_dir / "images" / "f4_obj")
    _expect(scene_dir, r"f4_obj: folder not found", holdout=2)


def test_empty_folder(scene_dir):
    for kind in ("f11", "f4_obj", "f4_bak"):
        for p in (scene_dir / "images" / kind).iterdir():
            p.unlink()
    _expect(scene_dir, r"f11: no image files", holdout=2)


def test_empty_llff_folder(tmp_path):
    write_scene(tmp_path / "s", n=3, layout="llff")
    for p in (tmp_path / "s" / "images").iterdir():
        p.unlink()
    _expect(tmp_path / "s", r"images: no image files", layout="llff", holdout=2)


def test_missing_scene_folder(tmp_path):
    _expect(tmp_path / "nowhere", r"nowhere: scene folder not found")


def test_no_images_to_resize_from(scene_dir):
    shutil.rmtree(scene_dir / "images")
    _expect(scene_dir, r"images_2: folder not found, and no .*images to resize from", factor=2, holdout=2)


@pytest.mark.parametrize("holdout", [1, 0, -3, 2.5, "8", True])
def test_bad_holdout(scene_dir, holdout):
    _expect(scene_dir, rf"holdout={holdout!r}", holdout=holdout)


def test_single_image_leaves_no_training_view(tmp_path):
    write_scene(tmp_path / "s", n=1)
    _expect(tmp_path / "s", r"holdout=8 with 1 image\(s\) leaves no training view")


@pytest.mark.parametrize("factor", [0, -2, 1.5, "2", True, None])
def test_bad_factor(scene_dir, factor):
    _expect(scene_dir, rf"factor={factor!r}: expected a positive int", factor=factor, holdout=2)


@pytest.mark.parametrize("kwargs,match", [({"layout": "blender"}, "layout="), ({"train_mix": "f8"}, "train_mix=")])
def test_bad_layout_and_mix(scene_dir, kwargs, match):
    _expect(scene_dir, match, **kwargs)


def test_bad_lens_truth_json(tmp_path):
    write_scene(tmp_path / "s", n=3, lens_truth=True)
    (tmp_path / "s" / "lens_truth.json").write_text("{broken")
    _expect(tmp_path / "s", r"lens_truth\.json: invalid JSON at line 1 column 2", holdout=2)


def test_bad_depth_count(tmp_path):
    write_scene(tmp_path / "s", n=3, depth=True)
    (tmp_path / "s" / "depth" / "001.npy").unlink()
    _expect(tmp_path / "s", r"depth: 2 depth files for 3 poses", holdout=2)


def test_bad_sparse_points(tmp_path):
    write_scene(tmp_path / "s", n=3, sparse=True)
    np.savez(tmp_path / "s" / "sparse_points.npz", xyz=np.zeros((4, 2)))
    _expect(tmp_path / "s", r"sparse_points\.npz: cannot read", holdout=2)


# --------------------------------------------------------------------------------------------------
# fuzz: corrupted poses_bounds arrays give DataError or a valid scene, never another exception


@pytest.fixture(scope="module")
def fuzz_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fuzz") / "s"
    write_scene(root, n=3, layout="llff")
    return root


_special = st.sampled_from([np.nan, np.inf, -np.inf, 0.0, -1.0, 1e-300, 1e300, -1e-12])


@st.composite
def corrupted_arrays(draw):
    n = 3
    valid = encode_poses_bounds(fixture_poses(n), 24, 32, 30.0, fixture_bounds(n))
    mode = draw(st.sampled_from(["entries", "shape", "random", "bounds", "centres"]))
    if mode == "centres":  # well-formed rotations; camera centres and bounds of any finite magnitude
        array = valid.copy()
        mags = st.floats(-1e6, 1e6, allow_nan=False) | st.floats(-1e300, 1e300, allow_nan=False)
        array[:, [3, 8, 13]] = np.array(draw(st.lists(mags, min_size=3 * n, max_size=3 * n))).reshape(n, 3)
        nears = st.floats(1e-3, 1e3) | st.floats(1e-300, 1e300)
        near = np.array(draw(st.lists(nears, min_size=n, max_size=n)))
        array[:, 15], array[:, 16] = near, near * draw(st.floats(1.01, 1e6))
        return array
    if mode == "entries":
        array = valid.copy()
        for _ in range(draw(st.integers(1, 4))):
            array[draw(st.integers(0, n - 1)), draw(st.integers(0, 16))] = draw(_special)
        return array
    if mode == "bounds":
        array = valid.copy()
        values = draw(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=2 * n, max_size=2 * n))
        array[:, 15:] = np.array(values).reshape(n, 2)
        return array
    if mode == "shape":
        rows = draw(st.integers(0, 5))
        cols = draw(st.sampled_from([0, 1, 15, 16, 17, 18]))
        ndim = draw(st.sampled_from([1, 2, 3]))
        base = np.resize(valid, rows * cols) if rows * cols else np.zeros(0)
        if ndim == 1:
            return base
        if ndim == 3:
            return base.reshape(rows, cols, 1) if rows * cols else np.zeros((rows, cols, 0))
        return base.reshape(rows, cols)
    values = draw(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=17 * n, max_size=17 * n))
    return np.array(values, dtype=np.float64).reshape(n, 17)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(array=corrupted_arrays(), ndc=st.booleans(), recenter=st.booleans())
def test_fuzz_poses_bounds_only_data_error(fuzz_root, array, ndc, recenter):
    np.save(fuzz_root / "poses_bounds.npy", array)
    try:
        scene = load_scene(fuzz_root, layout="llff", holdout=2, ndc=ndc, recenter=recenter)
    except DataError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    # a scene that loads must be usable: finite poses, positive bounds
    assert np.isfinite(scene.poses.numpy()).all() and 0 < scene.near < scene.far
    assert np.isfinite(scene.scale) and scene.scale > 0


@pytest.mark.parametrize("content,match", [
    (None, r"cannot read .*; expected a thing"),
    (b"\xff\xfe{", r"not UTF-8 text .*; expected a thing"),
    (b'{"a": 1,\n  oops}', r"invalid JSON at line 2 column 3 .*; expected a thing"),
])
def test_read_user_json_names_the_file(tmp_path, content, match):
    from dofnerf.errors import ConfigError
    from dofnerf.io import read_user_json

    path = tmp_path / "user.json"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(DataError, match=rf"^{re.escape(str(path))}: {match}"):
        read_user_json(path, "a thing")
    with pytest.raises(ConfigError, match=rf"^camera_path={re.escape(str(path))}: "):
        read_user_json(path, "a thing", ConfigError, key="camera_path")
