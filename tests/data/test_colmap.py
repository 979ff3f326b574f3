"""COLMAP end to end on a rendered textured scene, the conversions, the CLI and its failures."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from dofnerf.cli.colmap import main as colmap_main
from dofnerf.cli.colmap import parse
from dofnerf.data.colmap import colmap_to_opengl_c2w, run_colmap, umeyama
from dofnerf.data.llff import load_scene
from dofnerf.data.llff_format import decode_poses_bounds
from dofnerf.data.samplers import project_points, sparse_depth_targets
from dofnerf.data.scenes.generate import generate_scene
from dofnerf.errors import USER_ERROR_EXIT_CODE, DataError, DofnerfError
from dofnerf.io import write_png

H, W, FOCAL = 180, 240, 210.0


def _texture(seed: int, size: int = 256) -> np.ndarray:
    rng = np.random.default_rng(seed)
    tex = np.zeros((size, size, 3))
    for sigma, weight in ((1.0, 0.5), (3.0, 1.0), (8.0, 1.5)):
        layer = gaussian_filter(rng.standard_normal((size, size, 3)), (sigma, sigma, 0))
        tex += weight * layer / layer.std()
    return np.clip(0.5 + 0.12 * tex, 0, 1)


def _look_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    back = centre - target
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 1.0, 0.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    return np.stack([right, up, back, centre], axis=1)


# planes z = const: (z, xmin, xmax, ymin, ymax, texture seed)
PLANES = [(-6.0, -7.0, 7.0, -5.0, 5.0, 1), (-3.5, -1.6, 0.4, -1.1, 0.9, 2), (-2.6, 0.7, 1.7, -0.9, 0.4, 3)]


def render_planes(c2w: np.ndarray) -> np.ndarray:
    """Pinhole render (H, W, 3) of the textured axis-aligned planes from an OpenGL camera-to-world."""
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    cam = np.stack([(xs + 0.5 - W / 2) / FOCAL, -(ys + 0.5 - H / 2) / FOCAL, -np.ones_like(xs)], -1)
    d = cam @ c2w[:, :3].T
    o = c2w[:, 3]
    best = np.full((H, W), np.inf)
    image = np.zeros((H, W, 3))
    for z, x0, x1, y0, y1, seed in PLANES:
        s = (z - o[2]) / d[..., 2]
        px, py = o[0] + s * d[..., 0], o[1] + s * d[..., 1]
        hit = (s > 0) & (s < best) & (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
        tex = _texture(seed)
        u = np.clip((px - x0) / (x1 - x0) * (tex.shape[1] - 1), 0, tex.shape[1] - 1.001)
        v = np.clip((py - y0) / (y1 - y0) * (tex.shape[0] - 1), 0, tex.shape[0] - 1.001)
        iu, iv = np.floor(u).astype(int), np.floor(v).astype(int)
        fu, fv = (u - iu)[..., None], (v - iv)[..., None]
        colour = (
            tex[iv, iu] * (1 - fu) * (1 - fv) + tex[iv, iu + 1] * fu * (1 - fv)
            + tex[iv + 1, iu] * (1 - fu) * fv + tex[iv + 1, iu + 1] * fu * fv
        )
        image[hit] = colour[hit]
        best[hit] = s[hit]
    return image


def ground_truth_cameras() -> np.ndarray:
    """(9, 3, 4) forward-facing cameras on a 3 x 3 grid, looking at the scene centre."""
    poses = []
    for y in (-0.3, 0.0, 0.3):
        for x in (-0.6, 0.0, 0.6):
            centre = np.array([x, y, 0.05 * x * y])
            poses.append(_look_at(centre, np.array([0.1 * x, 0.0, -5.0])))
    return np.stack(poses)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> tuple[Path, np.ndarray]:
    folder = tmp_path_factory.mktemp("sfm") / "photos"
    folder.mkdir()
    poses = ground_truth_cameras()
    for i, c2w in enumerate(poses):
        write_png(folder / f"{i:03d}.png", render_planes(c2w))
    return folder, poses


@pytest.mark.slow
def test_colmap_recovers_cameras_up_to_similarity(rendered, tmp_path, capsys):
    folder, truth = rendered
    start = time.perf_counter()
    result = run_colmap(folder, tmp_path / "scene", matcher="exhaustive", camera_model="SIMPLE_PINHOLE")
    seconds = time.perf_counter() - start
    assert result.image_names == [f"{i:03d}.png" for i in range(9)]
    pb = np.load(result.poses_bounds_path)
    assert pb.shape == (9, 17) and np.isfinite(pb).all()
    scene = load_scene(tmp_path / "scene", layout="llff", holdout=4, bd_factor=None, recenter=False, ndc=False)
    est = scene.poses.double().numpy()
    s, rot, t = umeyama(est[:, :, 3], truth[:, :, 3])
    aligned = s * est[:, :, 3] @ rot.T + t
    err = np.linalg.norm(aligned - truth[:, :, 3], axis=1)
    spread = np.linalg.norm(truth[:, :, 3] - truth[:, :, 3].mean(0), axis=1).mean()
    rel = err.max() / spread
    # rotations agree too once aligned
    rot_err = max(
        np.degrees(np.arccos(np.clip((np.trace(truth[i, :, :3].T @ rot @ est[i, :, :3]) - 1) / 2, -1, 1)))
        for i in range(9)
    )
    print(
        f"\nCOLMAP: {seconds:.1f}s, {result.num_points} points, reproj {result.mean_reprojection_error_px:.3f}px, "
        f"centre error max {err.max():.4f} (rel {rel:.4f} of spread {spread:.3f}), rotation error max {rot_err:.3f} deg, "
        f"focal {scene.focal_px:.2f} (truth {FOCAL})"
    )
    assert rel < 0.02 and rot_err < 0.5
    assert abs(scene.focal_px - FOCAL) / FOCAL < 0.02
    assert result.mean_reprojection_error_px < 1.0
    # depth bounds bracket the planes' depths (scaled into the recovered units)
    near_truth, far_truth = 2.6, 6.0
    assert scene.near * s > 0.8 * near_truth and scene.far * s < 1.3 * far_truth / np.cos(np.radians(40))
    # sparse points reproject near their observations, and the loader's projection agrees
    targets = sparse_depth_targets(scene)
    assert targets is not None and all(len(v["depth"]) > 20 for v in targets.values())
    sp = np.load(result.sparse_points_path)
    first = sp["vis_image"] == 1
    px, _ = project_points(
        scene.poses[1].double(), scene.sparse_points["xyz"].double()[sp["vis_point"][first]], H, W, scene.focal_px
    )
    # COLMAP's keypoints are continuous coordinates (pixel i's centre at i + 0.5); ours are index units
    residual = np.linalg.norm(px.numpy() - (sp["vis_xy"][first] - 0.5), axis=1)
    assert np.median(residual) < 1.0
    assert (tmp_path / "scene" / "images" / "000.png").is_file()  # loadable as an llff scene


def test_colmap_cli_on_triplet_uses_f11_and_loads(rendered, tmp_path, monkeypatch, capsys):
    folder, _ = rendered
    root = tmp_path / "trip"
    for kind in ("f11", "f4_obj", "f4_bak"):
        (root / "images" / kind).mkdir(parents=True)
        for p in sorted(folder.iterdir()):
            (root / "images" / kind / p.name).write_bytes(p.read_bytes())
    code = colmap_main([f"images={root}", f"out={root}", "matcher=sequential"])
    assert code == 0
    err = capsys.readouterr().err
    assert "[colmap 1/4]" in err and "[colmap 4/4]" in err and "done: 9/9 images registered" in err
    monkeypatch.setenv("DOFNERF_CACHE", str(tmp_path / "cache"))
    scene = load_scene(root, holdout=4)
    assert scene.sparse_points is not None and scene.num_images == 9


@pytest.mark.slow
def test_colmap_too_few_images(tmp_path, capsys):
    (tmp_path / "two").mkdir()
    for i in range(2):
        write_png(tmp_path / "two" / f"{i}.png", np.zeros((8, 8, 3)))
    with pytest.raises(DataError, match="2 image\\(s\\); structure from motion needs at least 3"):
        run_colmap(tmp_path / "two", tmp_path / "out", progress=None)
    assert colmap_main([f"images={tmp_path / 'two'}", f"out={tmp_path / 'out'}"]) == USER_ERROR_EXIT_CODE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dofnerf-colmap: error:")


@pytest.mark.slow
def test_colmap_no_model_on_featureless_images(tmp_path):
    (tmp_path / "flat").mkdir()
    for i in range(4):
        write_png(tmp_path / "flat" / f"{i}.png", np.full((64, 64, 3), 0.5))
    with pytest.raises(DataError, match="no model .* try matcher=exhaustive"):
        run_colmap(tmp_path / "flat", tmp_path / "out", progress=None)
    assert not (tmp_path / "out" / "poses_bounds.npy").exists()


@pytest.mark.slow
def test_colmap_unreadable_image(tmp_path):
    (tmp_path / "bad").mkdir()
    for i in range(3):
        write_png(tmp_path / "bad" / f"{i}.png", np.zeros((8, 8, 3)))
    (tmp_path / "bad" / "1.png").write_bytes(b"broken")
    with pytest.raises(DataError, match="1.png: cannot read image"):
        run_colmap(tmp_path / "bad", tmp_path / "out", progress=None)


@pytest.mark.slow
def test_colmap_missing_folder_and_bad_args(tmp_path):
    with pytest.raises(DataError, match="nope: not found"):
        run_colmap(tmp_path / "nope", tmp_path / "out", progress=None)
    with pytest.raises(DataError, match="matcher='vocab'"):
        run_colmap(tmp_path, tmp_path / "out", matcher="vocab", progress=None)
    with pytest.raises(DofnerfError, match="missing out="):
        parse(["images=x"])
    with pytest.raises(DofnerfError, match="argument 'colour=red'"):
        parse(["images=x", "out=y", "colour=red"])
    assert parse(["images=x", "out=y", "num_threads=2"])["num_threads"] == 2


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    src = rng.standard_normal((10, 3))
    a = rng.standard_normal((3, 3))
    q, _ = np.linalg.qr(a)
    q *= np.sign(np.linalg.det(q))
    dst = 2.5 * src @ q.T + np.array([1.0, -2.0, 0.5])
    s, rot, t = umeyama(src, dst)
    assert s == pytest.approx(2.5) and np.allclose(rot, q) and np.allclose(t, [1.0, -2.0, 0.5])


def test_colmap_axes_conversion():
    # a camera at c looking down -z (OpenGL) is COLMAP R = diag(1, -1, -1), t = -R c
    c = np.array([1.0, 2.0, 3.0])
    rot = np.diag([1.0, -1.0, -1.0])
    cam_from_world = np.concatenate([rot, (-rot @ c)[:, None]], axis=1)[None]
    c2w = colmap_to_opengl_c2w(cam_from_world)[0]
    np.testing.assert_allclose(c2w, np.concatenate([np.eye(3), c[:, None]], axis=1))


@pytest.mark.slow
def test_colmap_on_builtin_scene_all_in_focus(tmp_path, monkeypatch, capsys):
    """End to end on the built-in generator's scene: structure from motion recovers its cameras."""
    monkeypatch.setenv("DOFNERF_CACHE", str(tmp_path / "cache"))
    root = generate_scene("cards", tmp_path / "cards", width=256, height=192, num_views=9,
                                   lens_samples=2, aa_samples=4)
    truth, _, _ = decode_poses_bounds(np.load(Path(root) / "poses_bounds.npy"))
    result = run_colmap(root, tmp_path / "sfm", camera_model="SIMPLE_PINHOLE")
    est, _, _ = decode_poses_bounds(np.load(result.poses_bounds_path))
    s, rot, t = umeyama(est[:, :, 3], truth[:, :, 3])
    err = np.linalg.norm(s * est[:, :, 3] @ rot.T + t - truth[:, :, 3], axis=1)
    spread = np.linalg.norm(truth[:, :, 3] - truth[:, :, 3].mean(0), axis=1).mean()
    print(f"\nbuilt-in cards 256x192, 9 views: centre error max {err.max():.5f} = {err.max() / spread:.4f} of spread, "
          f"{result.num_points} points, reproj {result.mean_reprojection_error_px:.3f}px, {result.seconds:.1f}s")
    assert err.max() / spread < 0.05
    # the triplet folder itself loads with the COLMAP points once they sit next to it
    scene = load_scene(root, holdout=4)
    assert scene.lens_truth is not None and scene.extras["depth"].shape == (9, 192, 256)


# --------------------------------------------------------------------------------------------------
# robustness: partial registration, video input, undistortion, per-image cameras


def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_partial_registration_keeps_registered_images(rendered, tmp_path, capsys):
    folder, _ = rendered
    photos = tmp_path / "photos"
    photos.mkdir()
    for p in sorted(folder.iterdir()):
        (photos / p.name).write_bytes(p.read_bytes())
    write_png(photos / "100.png", np.full((H, W, 3), 0.5))  # a featureless photo: it cannot register
    before = _tree(photos)
    result = run_colmap(photos, tmp_path / "scene", camera_model="SIMPLE_PINHOLE", num_threads=1, progress=print)
    out = capsys.readouterr().out
    assert result.unregistered == ["100.png"] and len(result.image_names) == 9
    assert "registered 9/10 images; left out (no pose): 100.png" in out and "done: 9/10 images registered" in out
    assert np.load(result.poses_bounds_path).shape == (9, 17)
    assert sorted(p.name for p in (tmp_path / "scene" / "images").iterdir()) == [f"{i:03d}.png" for i in range(9)]
    assert _tree(photos) == before  # the input is only read
    with pytest.raises(DataError, match="registered 9/10 images, fewer than min_registered=10 .*not registered: 100.png"):
        run_colmap(photos, tmp_path / "scene2", camera_model="SIMPLE_PINHOLE", min_registered=10, progress=None)
    with pytest.raises(DataError, match="is inside the input"):
        run_colmap(photos, photos / "out", progress=None)


def test_undistortion_and_per_image_cameras(rendered, tmp_path):
    folder, _ = rendered
    result = run_colmap(folder, tmp_path / "scene", camera_model="SIMPLE_RADIAL", camera_mode="per_image",
                        num_threads=1, progress=None)
    pb = np.load(result.poses_bounds_path)
    focal = pb[:, 14]
    # one camera per image: each row keeps its own focal length (refined separately, so not all equal)
    assert len(set(np.round(focal, 6))) > 1 and np.allclose(focal, FOCAL, rtol=0.03)
    # SIMPLE_RADIAL estimates a (small, non-zero) k: the scene is written undistorted, as a pinhole model
    assert result.undistorted
    import pycolmap

    model = pycolmap.Reconstruction(str(tmp_path / "scene" / "colmap" / "undistorted" / "sparse"))
    assert {c.model_name for c in model.cameras.values()} == {"PINHOLE"}
    images = sorted((tmp_path / "scene" / "images").iterdir())
    assert len(images) == 9 and images[0].read_bytes() != (folder / images[0].name).read_bytes()
    with pytest.warns(UserWarning, match="focal lengths differ"):
        scene = load_scene(tmp_path / "scene", layout="llff", holdout=4)
    assert scene.focal_px == pytest.approx(float(np.median(focal)))


def test_camera_mode_auto_reads_exif_focal_lengths(tmp_path):
    from PIL import Image

    from dofnerf.data.colmap import choose_camera_mode, exif_focal_lengths

    def photo(name: str, focal_mm):
        exif = Image.Exif()
        if focal_mm is not None:
            exif[0x920A] = focal_mm
        Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(tmp_path / name, exif=exif.tobytes())
        return tmp_path / name

    same = [photo("a.jpg", 4.5), photo("b.jpg", 4.5), photo("c.jpg", None)]
    assert exif_focal_lengths(same) == [4.5, 4.5, None]
    assert choose_camera_mode("auto", same) == "single"
    zoomed = same + [photo("d.jpg", 6.0)]
    assert choose_camera_mode("auto", zoomed) == "per_image"
    assert choose_camera_mode("single", zoomed) == "single"
    with pytest.raises(DataError, match="camera_mode='rig'"):
        choose_camera_mode("rig", same)
