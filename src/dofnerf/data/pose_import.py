"""Poses from what users already have, without feature matching: an existing COLMAP sparse model, or
a nerfstudio / instant-ngp ``transforms.json``. Both are written like a reconstruction
(:func:`dofnerf.data.colmap.write_llff_scene`): ``poses_bounds.npy`` (+ ``sparse_points.npz`` for a
COLMAP model, whose tracks give DS-NeRF its sparse depth) and ``images/``, into a new folder.

``transforms.json`` (the nerfstudio / instant-ngp convention): ``frames`` is a list of
``{file_path, transform_matrix}`` with a 4 x 4 camera-to-world matrix in OpenGL axes (x right, y up,
z backwards); intrinsics ``fl_x`` (and ``fl_y``), ``w``, ``h`` at the top level or per frame, or
``camera_angle_x`` (the horizontal field of view in radians). Depth bounds need points: the
``ply_file_path`` point cloud (nerfstudio writes it from COLMAP) gives each image the LLFF percentiles
of the depths of the points inside its view, or ``near`` / ``far`` are given by hand. nerfstudio's
``applied_transform`` (the world transform applied to the COLMAP frame) is undone, so the poses come
out in the frame of the COLMAP model they were made from. Distortion coefficients are not applied
(the images are assumed undistorted; a notice says so when they are non-zero).

Every check runs before anything is written; the input files are only read.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from dofnerf.data.colmap import (
    DISTORTION_ZERO,
    MIN_IMAGES,
    SfmResult,
    _check_out,
    _say,
    camera_from_world_matrices,
    camera_has_distortion,
    opengl_c2w_to_colmap,
    undistort_options,
    sparse_arrays,
    write_llff_scene,
)
from dofnerf.errors import DataError
from dofnerf.io import read_image, read_ply, read_user_json

#: Largest |R^T R - I| entry accepted for a transforms.json rotation (after removing a uniform scale).
ROTATION_TOLERANCE = 1e-4
#: Suffixes tried when a frame's ``file_path`` has none (the NeRF synthetic scenes' ``./train/r_0``).
FRAME_SUFFIXES = (".png", ".jpg", ".jpeg", ".PNG", ".JPG", ".JPEG")
#: Distortion keys of transforms.json.
DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")
MODEL_FILES = ("cameras", "images", "points3D")


# --------------------------------------------------------------------------------------------------
# an existing COLMAP sparse model


def check_model_folder(model: Path) -> str:
    """``bin`` or ``txt``: the format of the COLMAP model in ``model``; DataError naming what is missing."""
    if not model.is_dir():
        raise DataError(f"model={model}: folder not found; expected a COLMAP sparse model (e.g. sparse/0)")
    for fmt in ("bin", "txt"):
        if all((model / f"{name}.{fmt}").is_file() for name in MODEL_FILES):
            return fmt
    found = sorted(p.name for p in model.iterdir())
    raise DataError(f"model={model}: expected cameras, images and points3D as .bin or .txt; found {found or 'nothing'}")


def read_model(model: Path):
    """The pycolmap Reconstruction in ``model`` (text or binary)."""
    import pycolmap

    check_model_folder(model)
    pycolmap.logging.minloglevel = 3
    try:
        return pycolmap.Reconstruction(str(model))
    except Exception as exc:  # noqa: BLE001 - a corrupt model is a user-data problem
        raise DataError(f"model={model}: cannot read the COLMAP model ({type(exc).__name__}: {exc})") from None


def import_colmap_model(
    model: str | os.PathLike,
    out: str | os.PathLike,
    *,
    images: Optional[str | os.PathLike] = None,
    undistort: bool = True,
    progress: Optional[Callable[[str], None]] = print,
) -> SfmResult:
    """Write an LLFF scene from an existing COLMAP sparse model (``cameras/images/points3D``).

    Args:
        images: the model's image folder; copied (undistorted when the cameras have distortion and
            ``undistort``) into ``out/images``. Without it only the poses and points are written.
    """
    start = time.perf_counter()
    model, out = Path(model), Path(out)
    rec = read_model(model)
    names = sorted(image.name for image in rec.images.values() if image.has_pose)
    if len(names) < MIN_IMAGES:
        raise DataError(f"model={model}: {len(names)} registered image(s); expected at least {MIN_IMAGES}")
    inputs = [model] + ([Path(images)] if images is not None else [])
    _check_out(out, inputs)
    if images is not None:
        images = Path(images)
        if not images.is_dir():
            raise DataError(f"images={images}: folder not found; expected the model's image folder")
        absent = [n for n in names if not (images / n).is_file()]
        if absent:
            raise DataError(f"images={images}: {len(absent)} image(s) of the model are missing ({', '.join(absent[:5])})")
    distorted = any(camera_has_distortion(c) for c in rec.cameras.values())
    image_folder = None if images is None else images
    if distorted and undistort and images is not None:
        import pycolmap

        target = out / "colmap" / "undistorted"
        _say(progress, f"undistorting {len(names)} images into a pinhole model ({target})")
        pycolmap.undistort_images(str(target), str(model), str(images), image_names=names,
                                  undistort_options=undistort_options())
        rec = pycolmap.Reconstruction(str(target / "sparse"))
        image_folder = target / "images"
    elif distorted:
        _say(progress, "note: the cameras have distortion and no images= folder was given to undistort; "
                       "poses_bounds.npy keeps the distorted camera's focal length")
    cam_from_world, index = camera_from_world_matrices(rec, names)
    by_name = {image.name: image for image in rec.images.values()}
    cameras = [rec.cameras[by_name[n].camera_id] for n in names]
    sizes = {(int(c.width), int(c.height)) for c in cameras}
    if len(sizes) > 1:
        raise DataError(f"model={model}: cameras of different sizes {sorted(sizes)}; expected one image size")
    width, height = sizes.pop()
    focal = np.array([float(c.mean_focal_length()) for c in cameras])
    sparse = sparse_arrays(rec, index)
    files = None if image_folder is None else [image_folder / n for n in names]
    poses_path, points_path = write_llff_scene(out, names, cam_from_world, height, width, focal, sparse, image_files=files)
    result = SfmResult(poses_path, points_path, names, int(sparse["error"].size),
                       float(sparse["error"].mean()) if sparse["error"].size else float("nan"),
                       time.perf_counter() - start, undistorted=image_folder is not None and distorted and undistort,
                       focal_px=focal.tolist())
    _say(progress, f"done: {len(names)} images from {model}, {result.num_points} points -> {out}")
    return result


# --------------------------------------------------------------------------------------------------
# transforms.json


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise DataError(f"{where}: {value!r}; expected a finite number")
    return float(value)


def _intrinsic(frame: dict, top: dict, key: str) -> Any:
    return frame[key] if key in frame else top.get(key)


def parse_transforms(path: Path) -> dict:
    """Read and check a transforms.json. Returns ``names`` (sorted file names), ``files`` (paths),
    ``c2w`` (N, 3, 4) OpenGL, ``focal`` (N,), ``width``, ``height``, ``points`` ((M, 3) or None),
    ``distortion`` (bool); DataError naming the file and key for every malformed case."""
    if not path.is_file():
        raise DataError(f"transforms={path}: file not found")
    data = read_user_json(path, "a transforms.json")
    if not isinstance(data, dict):
        raise DataError(f"{path}: holds a {type(data).__name__}; expected an object with a 'frames' list")
    frames = data.get("frames")
    if not isinstance(frames, list) or not frames:
        raise DataError(f"{path}: 'frames' is {'missing' if frames is None else repr(frames)[:40]}; expected a non-empty list")
    if len(frames) < MIN_IMAGES:
        raise DataError(f"{path}: {len(frames)} frame(s); expected at least {MIN_IMAGES}")
    base = path.parent
    applied = np.eye(4)
    if "applied_transform" in data:
        m = np.asarray(data["applied_transform"], dtype=object)
        if m.shape not in ((3, 4), (4, 4)):
            raise DataError(f"{path}: applied_transform has shape {m.shape}; expected 3 x 4 or 4 x 4")
        applied[: m.shape[0]] = [[_number(v, f"{path}: applied_transform") for v in row] for row in m]
    undo = np.linalg.inv(applied)
    rows = []
    for k, frame in enumerate(frames):
        where = f"{path}: frames[{k}]"
        if not isinstance(frame, dict):
            raise DataError(f"{where}: {type(frame).__name__}; expected an object with file_path and transform_matrix")
        if not isinstance(frame.get("file_path"), str) or not frame["file_path"]:
            raise DataError(f"{where}.file_path: {frame.get('file_path')!r}; expected an image path")
        matrix = frame.get("transform_matrix")
        if not isinstance(matrix, list) or len(matrix) not in (3, 4) or any(not isinstance(r, list) or len(r) != 4 for r in matrix):
            raise DataError(f"{where}.transform_matrix: expected a 4 x 4 (or 3 x 4) list of numbers")
        m = np.eye(4)
        m[: len(matrix)] = [[_number(v, f"{where}.transform_matrix") for v in row] for row in matrix]
        m = undo @ m
        rot = m[:3, :3]
        scale = np.cbrt(np.linalg.det(rot))
        if not scale > 0 or np.abs((rot / scale).T @ (rot / scale) - np.eye(3)).max() > ROTATION_TOLERANCE:
            raise DataError(f"{where}.transform_matrix: its 3 x 3 part is not a rotation; expected camera-to-world")
        file = base / frame["file_path"]
        if not file.suffix or not file.is_file():
            candidates = [file] + [file.with_name(file.name + s) for s in FRAME_SUFFIXES]
            file = next((c for c in candidates if c.is_file()), file)
        if not file.is_file():
            raise DataError(f"{where}.file_path: {file} not found")
        w, h = _intrinsic(frame, data, "w"), _intrinsic(frame, data, "h")
        if w is None or h is None:
            image = read_image(file)
            h, w = image.shape[:2]
        w, h = int(_number(w, f"{where}: w")), int(_number(h, f"{where}: h"))
        fl_x, fl_y = _intrinsic(frame, data, "fl_x"), _intrinsic(frame, data, "fl_y")
        if fl_x is not None:
            focal = _number(fl_x, f"{where}: fl_x")
            if fl_y is not None:
                focal = 0.5 * (focal + _number(fl_y, f"{where}: fl_y"))
        elif data.get("camera_angle_x") is not None:
            angle = _number(data["camera_angle_x"], f"{path}: camera_angle_x")
            if not 0 < angle < math.pi:
                raise DataError(f"{path}: camera_angle_x={angle}; expected a field of view in radians in (0, pi)")
            focal = 0.5 * w / math.tan(0.5 * angle)
        else:
            raise DataError(f"{where}: no focal length; expected fl_x (pixels) or camera_angle_x (radians)")
        if focal <= 0:
            raise DataError(f"{where}: focal length {focal}; expected a positive number of pixels")
        distortion = any(abs(float(_intrinsic(frame, data, key) or 0.0)) > DISTORTION_ZERO for key in DISTORTION_KEYS)
        rows.append((file.name, file, m[:3, :4] / np.array([scale, scale, scale, 1.0]), focal, w, h, distortion))
    rows.sort(key=lambda r: r[0])
    names = [r[0] for r in rows]
    if len(set(names)) != len(names):
        raise DataError(f"{path}: two frames share the image file name {next(n for n in names if names.count(n) > 1)!r}")
    sizes = {(r[4], r[5]) for r in rows}
    if len(sizes) > 1:
        raise DataError(f"{path}: frames of different sizes {sorted(sizes)}; expected one image size")
    points = None
    if data.get("ply_file_path"):
        ply = base / str(data["ply_file_path"])
        points = read_ply(ply)["xyz"]
        points = points @ undo[:3, :3].T + undo[:3, 3]
    width, height = sizes.pop()
    return {
        "names": names, "files": [r[1] for r in rows], "c2w": np.stack([r[2] for r in rows]),
        "focal": np.array([r[3] for r in rows]), "width": width, "height": height, "points": points,
        "distortion": any(r[6] for r in rows),
    }


def projected_visibility(cam_from_world: np.ndarray, xyz: np.ndarray, height: int, width: int,
                         focal: np.ndarray) -> dict[str, np.ndarray]:
    """Sparse arrays (:func:`dofnerf.data.colmap.sparse_arrays` layout) with a point visible in every
    image whose view it falls inside (in front, within the frame; no occlusion test).

    Args:
        cam_from_world: (N, 3, 4) COLMAP. xyz: (M, 3). focal: (N,) pixels (principal point at the centre).
    """
    vis_point, vis_image, vis_xy = [], [], []
    for i in range(cam_from_world.shape[0]):
        cam = xyz @ cam_from_world[i, :, :3].T + cam_from_world[i, :, 3]
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = focal[i] * cam[:, 0] / z + width / 2
            v = focal[i] * cam[:, 1] / z + height / 2
        inside = (z > 0) & (u >= 0) & (u <= width) & (v >= 0) & (v <= height)
        idx = np.nonzero(inside)[0]
        vis_point.append(idx)
        vis_image.append(np.full(idx.size, i))
        vis_xy.append(np.stack([u[idx], v[idx]], axis=1))
    return {
        "xyz": np.asarray(xyz, dtype=np.float64).reshape(-1, 3),
        "error": np.zeros(len(xyz)),
        "vis_point": np.concatenate(vis_point).astype(np.int64),
        "vis_image": np.concatenate(vis_image).astype(np.int64),
        "vis_xy": np.concatenate(vis_xy).reshape(-1, 2),
    }


def import_transforms(
    transforms: str | os.PathLike,
    out: str | os.PathLike,
    *,
    near: Optional[float] = None,
    far: Optional[float] = None,
    progress: Optional[Callable[[str], None]] = print,
) -> SfmResult:
    """Write an LLFF scene from a transforms.json (see the module docstring).

    Args:
        near, far: depth bounds (the poses' units) for every image; default: from ``ply_file_path``.
    """
    start = time.perf_counter()
    transforms, out = Path(transforms), Path(out)
    parsed = parse_transforms(transforms)
    _check_out(out, [transforms.parent])
    cam_from_world = opengl_c2w_to_colmap(parsed["c2w"])
    n = len(parsed["names"])
    if near is not None or far is not None:
        if near is None or far is None or not 0 < float(near) < float(far):
            raise DataError(f"near={near}, far={far}: expected both, with 0 < near < far")
        bounds = np.tile([float(near), float(far)], (n, 1))
        sparse = None
    elif parsed["points"] is not None:
        sparse = projected_visibility(cam_from_world, parsed["points"], parsed["height"], parsed["width"], parsed["focal"])
        bounds = None
    else:
        raise DataError(f"{transforms}: no point cloud (ply_file_path) to take depth bounds from; give near=<depth> "
                        "far=<depth> in the poses' units")
    if parsed["distortion"]:
        _say(progress, f"note: {transforms} has non-zero distortion coefficients; they are not applied "
                       "(undistort the images first, or import the COLMAP model with model=)")
    poses_path, _ = write_llff_scene(out, parsed["names"], cam_from_world, parsed["height"], parsed["width"],
                                     parsed["focal"], sparse, write_sparse=False, image_files=parsed["files"],
                                     bounds=bounds)
    _say(progress, f"done: {n} images from {transforms} -> {out} (no sparse_points.npz: transforms.json has no "
                   "point tracks; import the COLMAP model with model= for DS-NeRF's sparse depth)")
    return SfmResult(poses_path, None, parsed["names"], 0, float("nan"), time.perf_counter() - start,
                     focal_px=parsed["focal"].tolist())
