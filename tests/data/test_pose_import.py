"""Pose import without feature matching: a COLMAP sparse model (text and binary) and a transforms.json
give the same poses_bounds.npy; malformed inputs end with one clear message and leave the input alone."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from dofnerf.cli.colmap import main as colmap_main
from dofnerf.data.colmap import opengl_c2w_to_colmap, colmap_to_opengl_c2w
from dofnerf.data.llff import load_scene
from dofnerf.data.pose_import import import_colmap_model, import_transforms, parse_transforms
from dofnerf.errors import USER_ERROR_EXIT_CODE, DataError
from dofnerf.io import read_ply, write_ply, write_png

H, W, FOCAL = 36, 48, 40.0


def _look_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    back = centre - target
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 1.0, 0.0], back)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(back, right), back, centre], axis=1)


def cameras() -> np.ndarray:
    """(6, 3, 4) OpenGL camera-to-world looking at the points."""
    return np.stack([_look_at(np.array([x, y, 0.1 * x]), np.array([0.0, 0.0, -5.0]))
                     for y in (-0.2, 0.2) for x in (-0.5, 0.0, 0.5)])


def points() -> np.ndarray:
    """(40, 3) points near (0, 0, -5), inside every camera's view."""
    rng = np.random.default_rng(1)
    return np.array([0.0, 0.0, -5.0]) + rng.uniform(-0.8, 0.8, (40, 3))


def quaternion(rot: np.ndarray) -> np.ndarray:
    """(qw, qx, qy, qz) of a rotation matrix (Shepperd's method)."""
    trace = np.trace(rot)
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        return np.array([0.25 * s, (rot[2, 1] - rot[1, 2]) / s, (rot[0, 2] - rot[2, 0]) / s, (rot[1, 0] - rot[0, 1]) / s])
    i = int(np.argmax(np.diag(rot)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + rot[i, i] - rot[j, j] - rot[k, k])
    q = np.zeros(4)
    q[0] = (rot[k, j] - rot[j, k]) / s
    q[1 + i] = 0.25 * s
    q[1 + j] = (rot[j, i] + rot[i, j]) / s
    q[1 + k] = (rot[k, i] + rot[i, k]) / s
    return q


def write_text_model(folder: Path, c2w: np.ndarray, xyz: np.ndarray, camera: str = f"PINHOLE {W} {H} {FOCAL!r} {FOCAL!r} {W / 2} {H / 2}") -> None:
    """A COLMAP text model: every point observed in every image (at its projection)."""
    folder.mkdir(parents=True)
    (folder / "cameras.txt").write_text(f"1 {camera}\n")
    w2c = opengl_c2w_to_colmap(c2w)
    lines, tracks = [], [[] for _ in xyz]
    for i, m in enumerate(w2c):
        q = quaternion(m[:, :3])
        lines.append(f"{i + 1} " + " ".join(repr(float(v)) for v in (*q, *m[:, 3])) + f" 1 {i:03d}.png")
        cam = xyz @ m[:, :3].T + m[:, 3]
        uv = FOCAL * cam[:, :2] / cam[:, 2:] + np.array([W / 2, H / 2])
        lines.append(" ".join(f"{float(u)!r} {float(v)!r} {k + 1}" for k, (u, v) in enumerate(uv)))
        for k in range(len(xyz)):
            tracks[k].append(f"{i + 1} {k}")
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    (folder / "points3D.txt").write_text("".join(
        f"{k + 1} {float(p[0])!r} {float(p[1])!r} {float(p[2])!r} 128 128 128 0.5 {' '.join(tracks[k])}\n" for k, p in enumerate(xyz)))


def write_transforms(folder: Path, c2w: np.ndarray, xyz: np.ndarray) -> Path:
    """transforms.json + images + an ASCII PLY of the points (nerfstudio's layout)."""
    (folder / "images").mkdir(parents=True)
    frames = []
    for i, m in enumerate(c2w):
        write_png(folder / "images" / f"{i:03d}.png", np.zeros((H, W, 3)))
        frames.append({"file_path": f"images/{i:03d}.png", "transform_matrix": np.vstack([m, [0, 0, 0, 1]]).tolist()})
    frames.reverse()  # the file's order is not the scene's: rows follow the image names
    ply = "ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nproperty float y\nproperty float z\n" \
          "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n" % len(xyz)
    ply += "".join(f"{float(p[0])!r} {float(p[1])!r} {float(p[2])!r} 10 20 30\n" for p in xyz)
    (folder / "sparse_pc.ply").write_text(ply)
    path = folder / "transforms.json"
    path.write_text(json.dumps({"fl_x": FOCAL, "fl_y": FOCAL, "cx": W / 2, "cy": H / 2, "w": W, "h": H,
                                "camera_model": "OPENCV", "ply_file_path": "sparse_pc.ply", "frames": frames}))
    return path


def tree_digest(folder: Path) -> str:
    digest = hashlib.sha1()
    for path in sorted(folder.rglob("*")):
        digest.update(str(path.relative_to(folder)).encode())
        if path.is_file():
            digest.update(path.read_bytes())
    return digest.hexdigest()


def test_colmap_text_binary_and_transforms_give_the_same_poses_bounds(tmp_path):
    import pycolmap

    c2w, xyz = cameras(), points()
    write_text_model(tmp_path / "text", c2w, xyz)
    (tmp_path / "bin").mkdir()
    pycolmap.Reconstruction(str(tmp_path / "text")).write_binary(str(tmp_path / "bin"))
    transforms = write_transforms(tmp_path / "ns", c2w, xyz)
    before = tree_digest(tmp_path / "ns")
    a = np.load(import_colmap_model(tmp_path / "text", tmp_path / "out_text", progress=None).poses_bounds_path)
    b = np.load(import_colmap_model(tmp_path / "bin", tmp_path / "out_bin", progress=None).poses_bounds_path)
    c = np.load(import_transforms(transforms, tmp_path / "out_ns", progress=None).poses_bounds_path)
    assert a.shape == (6, 17)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)
    np.testing.assert_allclose(a, c, rtol=0, atol=1e-6)
    # and they are the truth: the centres, the focal length and the LLFF depth percentiles
    pb = a[:, :15].reshape(-1, 3, 5)
    np.testing.assert_allclose(pb[:, :, 3], c2w[:, :, 3], atol=1e-6)
    np.testing.assert_allclose(pb[:, :, 4], np.tile([H, W, FOCAL], (6, 1)), atol=1e-9)
    depth = -np.einsum("nj,mnj->mn", c2w[:, :, 2], xyz[:, None, :] - c2w[None, :, :, 3])  # (points, cameras)
    np.testing.assert_allclose(a[:, 15], np.percentile(depth, 0.1, axis=0), atol=1e-6)
    assert tree_digest(tmp_path / "ns") == before
    # the imported transforms scene loads (images copied in name order)
    scene = load_scene(tmp_path / "out_ns", layout="llff", holdout=3, bd_factor=None, recenter=False, ndc=False)
    assert scene.num_images == 6 and scene.width == W
    np.testing.assert_allclose(scene.poses.double().numpy(), c2w, atol=1e-5)
    assert (tmp_path / "out_text" / "sparse_points.npz").is_file() and not (tmp_path / "out_ns" / "sparse_points.npz").exists()


def test_transforms_applied_transform_is_undone_and_near_far(tmp_path):
    c2w, xyz = cameras(), points()
    path = write_transforms(tmp_path / "ns", c2w, xyz)
    data = json.loads(path.read_text())
    applied = np.array([[0.0, 1, 0, 0.5], [1, 0, 0, -1], [0, 0, -1, 2]])  # nerfstudio's axis swap + a shift
    full = np.vstack([applied, [0, 0, 0, 1]])
    for frame in data["frames"]:
        frame["transform_matrix"] = (full @ np.array(frame["transform_matrix"])).tolist()
    data["applied_transform"] = applied.tolist()
    del data["ply_file_path"]
    path.write_text(json.dumps(data))
    with pytest.raises(DataError, match="no point cloud .* near=<depth> far=<depth>"):
        import_transforms(path, tmp_path / "o1", progress=None)
    assert not (tmp_path / "o1").exists()
    pb = np.load(import_transforms(path, tmp_path / "o2", near=2.0, far=9.0, progress=None).poses_bounds_path)
    np.testing.assert_allclose(pb[:, :15].reshape(-1, 3, 5)[:, :, 3], c2w[:, :, 3], atol=1e-9)
    np.testing.assert_allclose(pb[:, 15:], np.tile([2.0, 9.0], (6, 1)))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: "{not json", "invalid JSON at line 1"),
        (lambda d: [1, 2], "holds a list"),
        (lambda d: {**d, "frames": []}, "'frames' is \\[\\]"),
        (lambda d: {**d, "frames": d["frames"][:2]}, "2 frame\\(s\\)"),
        (lambda d: {**d, "frames": [{**f, "transform_matrix": [[1, 0]]} for f in d["frames"]]}, "frames\\[0\\].transform_matrix: expected a 4 x 4"),
        (lambda d: {**d, "frames": [{**f, "transform_matrix": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]} for f in d["frames"]]},
         "not a rotation"),
        (lambda d: {**d, "frames": [{**f, "file_path": "nope.png"} for f in d["frames"]]}, "nope.png not found"),
        (lambda d: {k: v for k, v in d.items() if k not in ("fl_x", "fl_y")}, "no focal length; expected fl_x"),
        (lambda d: {**d, "fl_x": "wide"}, "fl_x: 'wide'; expected a finite number"),
        (lambda d: {**d, "ply_file_path": "missing.ply"}, "missing.ply: cannot read"),
    ],
)
def test_malformed_transforms_one_message_input_unchanged(tmp_path, capsys, edit, message):
    path = write_transforms(tmp_path / "ns", cameras(), points())
    edited = edit(json.loads(path.read_text()))
    path.write_text(edited if isinstance(edited, str) else json.dumps(edited))
    before = tree_digest(tmp_path / "ns")
    with pytest.raises(DataError, match=message):
        parse_transforms(path)
    code = colmap_main([f"transforms={path}", f"out={tmp_path / 'out'}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == USER_ERROR_EXIT_CODE and len(err) == 1 and err[0].startswith("dofnerf-colmap: error:")
    assert tree_digest(tmp_path / "ns") == before and not (tmp_path / "out").exists()


def test_model_import_errors_and_out_inside_input(tmp_path, capsys):
    with pytest.raises(DataError, match="expected cameras, images and points3D"):
        import_colmap_model(tmp_path, tmp_path / "o", progress=None)
    write_text_model(tmp_path / "m", cameras(), points())
    with pytest.raises(DataError, match="is inside the input"):
        import_colmap_model(tmp_path / "m", tmp_path / "m" / "out", progress=None)
    (tmp_path / "imgs").mkdir()
    with pytest.raises(DataError, match="6 image\\(s\\) of the model are missing"):
        import_colmap_model(tmp_path / "m", tmp_path / "o", images=tmp_path / "imgs", progress=None)
    assert colmap_main([f"model={tmp_path / 'm'}", f"out={tmp_path / 'o'}", "frames=3"]) == USER_ERROR_EXIT_CODE
    assert "frames: not used with model=" in capsys.readouterr().err


def test_ply_round_trip_binary(tmp_path):
    rng = np.random.default_rng(0)
    xyz, rgb = rng.standard_normal((7, 3)), rng.integers(0, 256, (7, 3)).astype(np.uint8)
    write_ply(tmp_path / "p.ply", xyz, rgb)
    back = read_ply(tmp_path / "p.ply")
    np.testing.assert_allclose(back["xyz"], xyz.astype(np.float32))
    np.testing.assert_array_equal(back["rgb"], rgb)
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat ascii 1.0\nend_header\n")
    with pytest.raises(DataError, match="no vertex element"):
        read_ply(tmp_path / "bad.ply")


def test_opengl_colmap_round_trip():
    c2w = cameras()
    np.testing.assert_allclose(colmap_to_opengl_c2w(opengl_c2w_to_colmap(c2w)), c2w, atol=1e-12)
