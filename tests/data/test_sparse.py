"""Ground-truth sparse points (dofnerf.data.sparse) and the data.sparse_points config hook."""

import numpy as np
import pytest
import torch

from dofnerf.cli.sparse import main as sparse_cli
from dofnerf.data import sparse
from dofnerf.data.from_config import load_scene_from_config
from dofnerf.data.layout import SPARSE_POINTS_FILE
from dofnerf.data.llff import load_scene, read_sparse_points
from dofnerf.data.samplers import SparseDepthSampler, sparse_depth_targets
from dofnerf.errors import ConfigError, DataError
from dofnerf.testing.scene import CARD_DEPTH, CARD_HALF_SIZE, WALL_DEPTH, write_plane_scene

HOLDOUT = 4


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return write_plane_scene(tmp_path_factory.mktemp("planes") / "scene")


@pytest.fixture(scope="module")
def arrays(scene_dir):
    return sparse.read_scene_depth(scene_dir)


def test_points_lie_on_the_surfaces_and_reproject_to_their_pixel(arrays):
    c2w, depth, focal = arrays
    pts = sparse.sparse_points_from_arrays(c2w, depth, focal, count=300, seed=1, views=[1, 2])
    xyz = pts["xyz"]
    assert xyz.shape == (300, 3) and pts["error"].shape == (300,)
    on_card = np.isclose(xyz[:, 2], -CARD_DEPTH) & (np.abs(xyz[:, 0]) < CARD_HALF_SIZE[0] + 1e-9)
    on_wall = np.isclose(xyz[:, 2], -WALL_DEPTH)
    assert (on_card | on_wall).all() and on_card.any() and on_wall.any()
    # the first 150 came from view 1: they project back onto pixel centres of view 1
    pix, z = sparse.project(c2w[1], xyz[:150], depth.shape[1], depth.shape[2], focal)
    assert np.allclose(pix - np.floor(pix), 0.5, atol=1e-9)
    rows, cols = np.floor(pix[:, 1]).astype(int), np.floor(pix[:, 0]).astype(int)
    assert np.allclose(depth[1, rows, cols], z, rtol=1e-6)
    np.testing.assert_array_equal(pts["error"], sparse.GROUNDTRUTH_ERROR_PX)


def test_visibility_is_source_plus_unoccluded_in_bounds_views(arrays):
    c2w, depth, focal = arrays
    n, h, w = depth.shape
    pts = sparse.sparse_points_from_arrays(c2w, depth, focal, count=400, seed=0, views=[1, 5])
    listed = set(zip(pts["vis_point"].tolist(), pts["vis_image"].tolist()))
    occluded_seen = 0
    for v in range(n):
        pix, z = sparse.project(c2w[v], pts["xyz"], h, w, focal)
        inside = (pix[:, 0] >= 0) & (pix[:, 0] < w) & (pix[:, 1] >= 0) & (pix[:, 1] < h) & (z > 0)
        for j in range(len(z)):
            if not inside[j]:
                assert (j, v) not in listed or j < 200 and v == 1 or j >= 200 and v == 5
                continue
            d = depth[v, int(pix[j, 1]), int(pix[j, 0])]
            # independent depth test: the surface seen there is not clearly in front of the point
            visible = z[j] <= d * 1.001 or abs(z[j] - d) < 1e-6
            if not visible:
                occluded_seen += 1
            source = (j < 200 and v == 1) or (j >= 200 and v == 5)
            assert ((j, v) in listed) == (visible or source), (j, v, z[j], d)
    assert occluded_seen > 0  # the card hides some wall points in some views
    views_per_point = np.bincount(pts["vis_point"], minlength=400)
    assert views_per_point.min() >= 1 and views_per_point.mean() > 3


def test_depth_test_tolerance_and_invalid_depth():
    c2w = np.zeros((2, 3, 4))
    c2w[:, :, :3] = np.eye(3)
    depth = np.full((2, 4, 4), 10.0)
    xyz = np.array([[0.0, 0.0, -10.0]])
    tol = sparse.DEPTH_TEST_RELATIVE_TOLERANCE
    # the other view's surface slightly in front (within tol): visible; clearly in front: occluded
    depth[1] = 10.0 / (1 + 0.5 * tol)
    _, img = sparse.visibility(c2w, depth, 4.0, xyz, np.array([0]))
    assert img.tolist() == [0, 1]
    depth[1] = 10.0 / (1 + 2 * tol)
    _, img = sparse.visibility(c2w, depth, 4.0, xyz, np.array([0]))
    assert img.tolist() == [0]
    # no surface (inf / 0) in the other view: nothing occludes the point
    depth[1] = np.inf
    assert sparse.visibility(c2w, depth, 4.0, xyz, np.array([0]))[1].tolist() == [0, 1]
    # pixels without a surface are never sampled
    depth[0] = np.inf
    depth[0, 2, 3] = 0.0
    depth[0, 1, 1] = 5.0
    pts = sparse.sparse_points_from_arrays(c2w, depth, 4.0, count=5, views=[0])
    assert pts["xyz"].shape == (1, 3) and np.isclose(pts["xyz"][0, 2], -5.0)
    depth[0, 1, 1] = np.nan
    with pytest.raises(DataError, match="no view has a valid"):
        sparse.sparse_points_from_arrays(c2w, depth, 4.0, count=5, views=[0])


def test_count_seed_views_and_errors(arrays):
    c2w, depth, focal = arrays
    a = sparse.sparse_points_from_arrays(c2w, depth, focal, count=101, seed=3, views=[1, 2, 3])
    b = sparse.sparse_points_from_arrays(c2w, depth, focal, count=101, seed=3, views=[1, 2, 3])
    c = sparse.sparse_points_from_arrays(c2w, depth, focal, count=101, seed=4, views=[1, 2, 3])
    assert all(np.array_equal(a[k], b[k]) for k in a) and not np.array_equal(a["xyz"], c["xyz"])
    assert a["xyz"].shape[0] == 101
    with pytest.raises(DataError, match="count=0"):
        sparse.sparse_points_from_arrays(c2w, depth, focal, count=0)
    with pytest.raises(DataError, match="views="):
        sparse.sparse_points_from_arrays(c2w, depth, focal, views=[99])
    with pytest.raises(DataError, match="expected"):
        sparse.sparse_points_from_arrays(c2w[:2], depth, focal)
    assert sparse.training_views(8, 4) == [1, 2, 3, 5, 6, 7]


def test_file_round_trip_through_the_loader(scene_dir, tmp_path):
    path = tmp_path / "points.npz"
    pts = sparse.sparse_points_from_depth(scene_dir, count=120, views=[1, 2, 3])
    sparse.write_sparse_points(path, pts)
    assert not list(tmp_path.glob(".*tmp*"))  # atomic: no temporary left behind
    scale, transform = sparse.working_transform(scene_dir)
    loaded = read_sparse_points(path, 8, scale, transform)
    assert loaded["xyz"].shape == (120, 3) and len(loaded["visibility"]) == 8
    scene = load_scene(scene_dir, holdout=HOLDOUT)
    assert np.isclose(scene.scale, scale)
    scene.sparse_points = loaded
    targets = sparse_depth_targets(scene)
    for i, target in targets.items():
        # camera depth of every target is a plane's depth (cameras at z = 0 looking down -z)
        dataset_depth = target["depth"].numpy() / scene.scale
        assert np.all(np.isclose(dataset_depth, CARD_DEPTH, rtol=1e-4) | np.isclose(dataset_depth, WALL_DEPTH, rtol=1e-4))
    batch = SparseDepthSampler(scene, 64).sample(0)
    # rays through the projected pixel reach the point at the target t (NDC): compare NDC points
    rays = batch["rays"]
    hit = rays.origins + batch["t"][:, None] * rays.directions
    from dofnerf.data.rays import ndc_to_world

    world = ndc_to_world(hit.double(), scene.height, scene.width, scene.focal_px, scene.ndc_near)
    xyz = scene.sparse_points["xyz"].double()
    nearest = torch.cdist(world, xyz).min(dim=1).values
    assert float(nearest.max()) < 1e-3


def test_config_hook_groundtruth_none_colmap(scene_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("DOFNERF_CACHE", str(tmp_path / "cache"))
    before = sorted(p.name for p in scene_dir.iterdir())
    data = {"kind": "path", "root": str(scene_dir), "scene": "planes", "layout": "triplet", "factor": 1,
            "holdout": HOLDOUT, "ndc": True, "sparse_points": "groundtruth", "sparse_points_count": 90}
    scene = load_scene_from_config(data)
    assert scene.sparse_points["xyz"].shape == (90, 3)
    # the user's folder is untouched; the points are cached under their own name
    assert sorted(p.name for p in scene_dir.iterdir()) == before
    cached = list((tmp_path / "cache").rglob("sparse_points_groundtruth_n90_s0_h4.npz"))
    assert len(cached) == 1
    # sources are training views only
    vis = [v.numel() for v in scene.sparse_points["visibility"]]
    assert len(vis) == 8 and all(n > 0 for n in vis)
    # built-in scenes: cached inside their (generated) folder
    assert sparse.groundtruth_points_path(scene_dir, builtin=True, count=5, seed=1, holdout=8) == (
        scene_dir / "sparse_points_groundtruth_n5_s1_h8.npz"
    )
    assert load_scene_from_config({**data, "sparse_points": "none"}).sparse_points is None
    with pytest.raises(DataError, match=f"{SPARSE_POINTS_FILE}: file not found .data.sparse_points=colmap"):
        load_scene_from_config({**data, "sparse_points": "colmap"})
    with pytest.raises(ConfigError, match="data.sparse_points='lidar'"):
        load_scene_from_config({**data, "sparse_points": "lidar"})


def test_colmap_choice_uses_the_folder_file_and_none_strips_it(tmp_path):
    folder = write_plane_scene(tmp_path / "scene", num_views=4)
    sparse.write_sparse_points(folder / SPARSE_POINTS_FILE, sparse.sparse_points_from_depth(folder, count=10))
    data = {"kind": "path", "root": str(folder), "scene": "s", "holdout": 2, "sparse_points": "colmap"}
    assert load_scene_from_config(data).sparse_points["xyz"].shape == (10, 3)
    assert load_scene_from_config({**data, "sparse_points": "none"}).sparse_points is None
    assert load_scene_from_config({**data, "sparse_points": None}).sparse_points is None


@pytest.mark.slow
def test_missing_depth_folder_and_cli(tmp_path, capsys):
    folder = write_plane_scene(tmp_path / "nodepth", num_views=4, depth=False)
    with pytest.raises(DataError, match="depth: folder not found"):
        sparse.sparse_points_from_depth(folder)
    assert sparse_cli([str(folder)]) == 2
    assert "error:" in capsys.readouterr().err
    folder = write_plane_scene(tmp_path / "withdepth", num_views=4)
    assert sparse_cli([str(folder), "--count", "40", "--holdout", "2"]) == 0
    with np.load(folder / SPARSE_POINTS_FILE) as f:
        assert f["xyz"].shape == (40, 3) and set(f.files) == {"xyz", "error", "vis_point", "vis_image"}
