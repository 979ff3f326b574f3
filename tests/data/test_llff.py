"""Loading the triplet and LLFF layouts: units, splits, training mix, resize cache, extras."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest
import torch

from dofnerf.data.layout import training_kind
from dofnerf.data.llff import average_pose, lens_truth_working, load_scene, split_ids
from dofnerf.data.llff_format import encode_poses_bounds
from dofnerf.data.samplers import project_points
from dofnerf.errors import DataError
from dofnerf.io import read_image

from . import FIXTURE_FOCAL, FIXTURE_H, FIXTURE_W, fixture_image, tree_hash, write_scene


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DOFNERF_CACHE", str(tmp_path / "cache"))


def test_triplet_split_and_alternate_mix(tmp_path):
    write_scene(tmp_path / "s", n=10)
    scene = load_scene(tmp_path / "s", holdout=4)
    assert scene.test_ids.tolist() == [0, 4, 8]
    assert scene.train_ids.tolist() == [1, 2, 3, 5, 6, 7, 9]
    expect = ["f11", "f4_bak", "f4_obj", "f4_bak", "f11", "f4_bak", "f4_obj", "f4_bak", "f11", "f4_bak"]
    assert scene.kinds == expect
    for i, kind in enumerate(expect):
        torch.testing.assert_close(scene.images[i], torch.from_numpy(fixture_image(i, kind)).float() / 255)
        torch.testing.assert_close(scene.aif_images[i], torch.from_numpy(fixture_image(i, "f11")).float() / 255)
    assert scene.images.shape == (10, FIXTURE_H, FIXTURE_W, 3) and scene.images.dtype == torch.float32
    assert scene.name == "s" and scene.ndc and scene.ndc_near == 1.0


@pytest.mark.parametrize("mix", ["f4_obj", "f4_bak", "f11"])
def test_single_kind_mix(tmp_path, mix):
    write_scene(tmp_path / "s", n=5)
    scene = load_scene(tmp_path / "s", holdout=3, train_mix=mix)
    assert scene.kinds == ["f11", mix, mix, "f11", mix]
    torch.testing.assert_close(scene.images[2], torch.from_numpy(fixture_image(2, mix)).float() / 255)


def test_training_kind_reference_rule():
    assert [training_kind(i, "alternate") for i in range(4)] == ["f4_obj", "f4_bak", "f4_obj", "f4_bak"]


def test_rescale_recenter_units(tmp_path):
    truth = write_scene(tmp_path / "s", n=6)
    scene = load_scene(tmp_path / "s")
    expected_scale = 1.0 / (truth["bounds"].min() * 0.75)
    assert scene.scale == pytest.approx(expected_scale)
    assert scene.near == pytest.approx(1.0 / 0.75)
    assert scene.far == pytest.approx(truth["bounds"].max() * expected_scale)
    torch.testing.assert_close(scene.extras["bounds"], torch.from_numpy(truth["bounds"] * expected_scale).float())
    # recentred: the average pose is the identity
    np.testing.assert_allclose(average_pose(scene.poses.double().numpy()), np.eye(4)[:3], atol=1e-5)
    # rigid + scale: camera distances scale by `scale`, rotations stay orthonormal
    c_ds = truth["poses"][:, :, 3]
    c_wk = scene.poses[:, :, 3].double().numpy()
    d_ds = np.linalg.norm(c_ds[:, None] - c_ds[None], axis=-1)
    d_wk = np.linalg.norm(c_wk[:, None] - c_wk[None], axis=-1)
    np.testing.assert_allclose(d_wk, d_ds * expected_scale, atol=1e-5)
    # relative rotations are preserved
    r_ds, r_wk = truth["poses"][:, :, :3], scene.poses[:, :, :3].double().numpy()
    np.testing.assert_allclose(r_wk[0].T @ r_wk[1], r_ds[0].T @ r_ds[1], atol=1e-5)
    assert scene.focal_px == FIXTURE_FOCAL


def test_no_rescale_no_recenter_keeps_dataset_units(tmp_path):
    truth = write_scene(tmp_path / "s", n=4)
    scene = load_scene(tmp_path / "s", bd_factor=None, recenter=False, ndc=False, holdout=2)
    assert scene.scale == 1.0 and not scene.ndc
    np.testing.assert_allclose(scene.poses.double().numpy(), truth["poses"], atol=1e-6)
    assert scene.near == pytest.approx(truth["bounds"].min())


def test_factor_resize_written_next_to_writable_data_once(tmp_path):
    write_scene(tmp_path / "s", n=4)
    scene = load_scene(tmp_path / "s", factor=2, holdout=2)
    assert scene.height == FIXTURE_H // 2 and scene.width == FIXTURE_W // 2
    assert scene.focal_px == FIXTURE_FOCAL / 2
    folder = tmp_path / "s" / "images_2"
    assert sorted(p.name for p in folder.iterdir()) == ["f11", "f4_bak", "f4_obj"]
    # area resize: each output pixel is the mean of its 2x2 block (then 8-bit quantised)
    full = fixture_image(1, "f4_bak").astype(np.float64) / 255
    block = full.reshape(FIXTURE_H // 2, 2, FIXTURE_W // 2, 2, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(scene.images[1].numpy(), block, atol=0.5 / 255 + 1e-6)
    mtime = (folder / "f11" / "000.png").stat().st_mtime_ns
    before = tree_hash(tmp_path / "s")
    again = load_scene(tmp_path / "s", factor=2, holdout=2)
    assert (folder / "f11" / "000.png").stat().st_mtime_ns == mtime
    assert tree_hash(tmp_path / "s") == before
    torch.testing.assert_close(again.images, scene.images)
    assert not list((tmp_path / "s").glob(".images_2*"))  # no temporary folder left


def test_factor_resize_goes_to_cache_when_data_is_read_only(tmp_path):
    root = tmp_path / "s"
    write_scene(root, n=4, lens_truth=True, depth=True, sparse=True)
    before = tree_hash(root)
    modes = {}
    for dirpath, _, _ in os.walk(root):
        modes[dirpath] = os.stat(dirpath).st_mode
    try:
        for dirpath in modes:
            os.chmod(dirpath, stat.S_IRUSR | stat.S_IXUSR | stat.S_IRGRP | stat.S_IXGRP)
        scene = load_scene(root, factor=2, holdout=2)
        assert tree_hash(root) == before  # nothing written, nothing changed
        assert scene.extras["image_folder"].startswith(str(tmp_path / "cache"))
        assert scene.height == FIXTURE_H // 2
        again = load_scene(root, factor=2, holdout=2)  # reuses the cache
        torch.testing.assert_close(again.images, scene.images)
    finally:
        for dirpath, mode in modes.items():
            os.chmod(dirpath, mode)
    assert tree_hash(root) == before


def test_existing_factor_folder_is_used(tmp_path):
    root = tmp_path / "s"
    write_scene(root, n=3, layout="llff")
    os.rename(root / "images", root / "images_4")  # only the downsampled folder exists
    scene = load_scene(root, layout="llff", factor=4, holdout=3)
    assert scene.focal_px == FIXTURE_FOCAL / 4 and scene.height == FIXTURE_H  # size from the files


def test_llff_layout_test_target_is_the_image_itself(tmp_path):
    write_scene(tmp_path / "s", n=5, layout="llff")
    scene = load_scene(tmp_path / "s", layout="llff", holdout=2)
    assert scene.kinds == ["f11"] * 5 and scene.aif_images is not None
    torch.testing.assert_close(scene.images[0], torch.from_numpy(fixture_image(0, "")).float() / 255)


def test_llff_layout_with_aif_folder(tmp_path):
    root = tmp_path / "s"
    write_scene(root, n=4, layout="llff")
    write_scene(tmp_path / "t", n=4)  # borrow its f11 folder as the all-in-focus images
    os.rename(tmp_path / "t" / "images" / "f11", root / "aif")
    scene = load_scene(root, layout="llff", holdout=2, llff_kind="f4_bak", aif_folder="aif")
    assert scene.kinds == ["f11", "f4_bak", "f11", "f4_bak"]
    torch.testing.assert_close(scene.images[0], torch.from_numpy(fixture_image(0, "f11")).float() / 255)
    torch.testing.assert_close(scene.images[1], torch.from_numpy(fixture_image(1, "")).float() / 255)


def test_lens_truth_depth_and_units(tmp_path):
    truth = write_scene(tmp_path / "s", n=4, lens_truth=True, depth=True)
    scene = load_scene(tmp_path / "s", holdout=2, factor=2)
    by_key = {(e["index"], e["kind"]): e for e in truth["lens"]}
    for i, lt in enumerate(scene.lens_truth):
        e = by_key[(i, scene.kinds[i])]
        assert lt.kind == scene.kinds[i]
        # dataset units for disparity, K in pixels of the loaded (factor 2) resolution
        assert lt.focus_disparity == pytest.approx(1.0 / e["focus_distance"])
        assert lt.K_px_per_disparity == pytest.approx(e["focal_px"] * e["aperture_diameter"] / 2 / 2)
    working = lens_truth_working(scene)
    assert working[1]["focus_disparity"] == pytest.approx(scene.lens_truth[1].focus_disparity / scene.scale)
    assert working[1]["K_px_per_disparity"] == pytest.approx(scene.lens_truth[1].K_px_per_disparity * scene.scale)
    depth = scene.extras["depth"]
    assert depth.shape == (4, FIXTURE_H // 2, FIXTURE_W // 2)
    torch.testing.assert_close(depth[2, 3, 5], torch.tensor(truth["depth"][2, 7, 11] * scene.scale, dtype=torch.float32))


def test_sparse_points_in_working_units(tmp_path):
    truth = write_scene(tmp_path / "s", n=4, sparse=True)
    scene = load_scene(tmp_path / "s", holdout=2)
    sp = scene.sparse_points
    assert sp["xyz"].shape == (40, 3) and len(sp["visibility"]) == 4
    torch.testing.assert_close(sp["error"], torch.from_numpy(truth["error"]).float())
    # projecting with working poses gives the same pixels and depth * scale as in dataset units
    ds_pose = torch.from_numpy(truth["poses"][1])
    px_ds, z_ds = project_points(ds_pose, torch.from_numpy(truth["xyz"]), FIXTURE_H, FIXTURE_W, FIXTURE_FOCAL)
    px_wk, z_wk = project_points(scene.poses[1].double(), sp["xyz"].double(), FIXTURE_H, FIXTURE_W, FIXTURE_FOCAL)
    torch.testing.assert_close(px_wk, px_ds, atol=1e-3, rtol=1e-4)
    torch.testing.assert_close(z_wk, z_ds * scene.scale, atol=1e-4, rtol=1e-4)


def test_split_ids_rule():
    train, test = split_ids(9, 8)
    assert test.tolist() == [0, 8] and train.tolist() == list(range(1, 8))
    with pytest.raises(DataError, match="holdout=1"):
        split_ids(5, 1)


def test_any_image_suffix_and_sorted_names(tmp_path):
    import imageio.v3 as iio

    root = tmp_path / "s"
    (root / "images").mkdir(parents=True)
    poses = np.stack([np.concatenate([np.eye(3), [[0.1 * i], [0], [0]]], 1) for i in range(3)])
    np.save(root / "poses_bounds.npy", encode_poses_bounds(poses, 8, 8, 8.0, np.tile([[1.0, 5.0]], (3, 1))))
    for i, name in enumerate(["b.jpg", "a.png", "c.bmp"]):
        iio.imwrite(root / "images" / name, np.full((8, 8, 3), 40 * (i + 1), np.uint8))
    scene = load_scene(root, layout="llff", holdout=2)
    assert [os.path.basename(p) for p in scene.extras["files"]["f11"]] == ["a.png", "b.jpg", "c.bmp"]
    np.testing.assert_allclose(scene.images[0].numpy(), read_image(root / "images" / "a.png"))


def test_cache_is_refreshed_when_source_images_change(tmp_path):
    root = tmp_path / "s"
    write_scene(root, n=3, layout="llff")
    os.chmod(root, stat.S_IRUSR | stat.S_IXUSR)
    try:
        first = load_scene(root, layout="llff", factor=2, holdout=2)
        os.chmod(root / "images", stat.S_IRWXU)
        from dofnerf.io import write_png

        write_png(root / "images" / "001.png", np.zeros((FIXTURE_H, FIXTURE_W, 3), np.uint8))
        second = load_scene(root, layout="llff", factor=2, holdout=2)
    finally:
        os.chmod(root, stat.S_IRWXU)
    assert first.extras["image_folder"] != second.extras["image_folder"]
    assert second.images[1].abs().max() == 0 and first.images[1].abs().max() > 0
