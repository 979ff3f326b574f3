"""Ground-truth sparse points: a scene's depth maps turned into DS-NeRF's sparse COLMAP-like points.

The built-in scenes ship exact depth maps (``depth/NNN.npy``: z along each camera's optical axis,
dataset units, one per pose of ``poses_bounds.npy``). :func:`sparse_points_from_depth` samples pixels
of the training views, unprojects them with their depth into world points in the *dataset frame* (the
frame of ``poses_bounds.npy``), and computes each point's visibility: the view it came from plus every
other view in which it projects inside the image and passes a depth test against that view's depth map
(not occluded). The result is exactly the ``sparse_points.npz`` format that
:func:`dofnerf.data.llff.read_sparse_points` reads (``xyz`` (M, 3), ``error`` (M,) pixels,
``vis_point`` (K,), ``vis_image`` (K,)).

Pixel convention of the depth maps: depth ``[i, j]`` is the depth through the pixel *centre*, image
point ``(j + 0.5, i + 0.5)`` (this is how the built-in scene generator renders its depth maps; see
``dofnerf.data.scenes.thinlens.render_depth``), principal point at ``(W / 2, H / 2)``, camera-frame
direction ``((x - W/2) / f, -(y - H/2) / f, -1)`` in OpenGL axes, as everywhere in dofnerf.

Command line: ``python -m dofnerf.cli.sparse <scene_dir> --count 2000`` writes
``<scene_dir>/sparse_points.npz`` (:mod:`dofnerf.cli.sparse`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from dofnerf.data.layout import DEPTH_FOLDER, POSES_BOUNDS_FILE, SPARSE_POINTS_FILE
from dofnerf.data.llff import cache_root, normalize_scene, read_poses_bounds, read_sparse_points, split_ids
from dofnerf.data.llff_format import decode_poses_bounds
from dofnerf.errors import ConfigError, DataError
from dofnerf.io import atomic_write

GROUNDTRUTH_ERROR_PX = 0.5
"""Reprojection error written for ground-truth points (pixels). The points are exact, so any constant
works; a constant makes every point's DS-NeRF weight ``2 exp(-1)`` and puts every point at the mean
error, so the depth loss's Gaussian width is exactly its configured ``sigma`` (see dofnerf-dsnerf)."""

DEPTH_TEST_RELATIVE_TOLERANCE = 0.02
"""A point at camera depth z is visible in a view when ``z <= d * (1 + tol)``, d the view's depth map at
the pixel it projects to. Guards the depth test against the half-pixel offset between the projected
point and the depth map's pixel centre on slanted surfaces (a 2% slack; occluders in the built-in
scenes are far more than 2% in front)."""

MIN_VALID_DEPTH = 1e-6
"""Depth-map values at or below this (dataset units), NaN or inf mean "no surface" and are never sampled
(guards the unprojection); projected points closer than this to a camera are not visible in it
(guards the division by depth in the projection)."""

PIXEL_CENTRE_OFFSET = 0.5
"""Image coordinate of pixel ``j``'s centre is ``j + 0.5`` (see the module docstring)."""

DEFAULT_COUNT = 2000
"""Default number of sampled points (COLMAP gives a few thousand on an LLFF scene)."""


def _camera_dirs(x: np.ndarray, y: np.ndarray, height: int, width: int, focal_px: float) -> np.ndarray:
    """Camera-space directions (M, 3) with z = -1 for image points (x, y) (float pixels)."""
    return np.stack([(x - width * 0.5) / focal_px, -(y - height * 0.5) / focal_px, -np.ones_like(x)], axis=-1)


def project(c2w: np.ndarray, xyz: np.ndarray, height: int, width: int, focal_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into one camera.

    Args:
        c2w: (3, 4) OpenGL camera-to-world. xyz: (M, 3) world points.
    Returns:
        image points (M, 2) (x, y) in continuous pixel coordinates (pixel j covers [j, j + 1)) and the
        depth (M,) along the optical axis (positive in front of the camera).
    """
    cam = (xyz - c2w[:, 3]) @ c2w[:, :3]  # R^T (x - c)
    depth = -cam[:, 2]
    safe = np.where(depth > MIN_VALID_DEPTH, depth, MIN_VALID_DEPTH)
    x = cam[:, 0] / safe * focal_px + width * 0.5
    y = -cam[:, 1] / safe * focal_px + height * 0.5
    return np.stack([x, y], axis=-1), depth


def unproject(c2w: np.ndarray, pixels_ij: np.ndarray, depth: np.ndarray, height: int, width: int, focal_px: float) -> np.ndarray:
    """World points (M, 3) of pixels (M, 2) (row i, column j) at optical-axis depth (M,)."""
    x = pixels_ij[:, 1] + PIXEL_CENTRE_OFFSET
    y = pixels_ij[:, 0] + PIXEL_CENTRE_OFFSET
    cam = _camera_dirs(x.astype(np.float64), y.astype(np.float64), height, width, focal_px) * depth[:, None]
    return cam @ c2w[:, :3].T + c2w[:, 3]


def visibility(
    c2w: np.ndarray, depth_maps: np.ndarray, focal_px: float, xyz: np.ndarray, source: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Visibility of points in every view (projection in bounds + depth test), as parallel arrays.

    Args:
        c2w: (N, 3, 4) poses; depth_maps: (N, H, W) depth along each optical axis (same frame/units as
            c2w); focal_px: focal length at the depth maps' resolution; xyz: (M, 3); source: (M,) int view
            each point was sampled from (always counted as visible there).
    Returns:
        vis_point (K,) and vis_image (K,) int64, sorted by (point, image).
    """
    n, height, width = depth_maps.shape
    m = xyz.shape[0]
    seen = np.zeros((m, n), dtype=bool)
    seen[np.arange(m), source] = True
    for v in range(n):
        pix, z = project(c2w[v], xyz, height, width, focal_px)
        inside = (z > MIN_VALID_DEPTH) & (pix[:, 0] >= 0) & (pix[:, 0] < width) & (pix[:, 1] >= 0) & (pix[:, 1] < height)
        idx = np.nonzero(inside)[0]
        if idx.size == 0:
            continue
        cols = np.clip(np.floor(pix[idx, 0]).astype(np.int64), 0, width - 1)
        rows = np.clip(np.floor(pix[idx, 1]).astype(np.int64), 0, height - 1)
        d = depth_maps[v, rows, cols].astype(np.float64)
        # no surface there (inf / NaN / 0): nothing occludes the point
        open_ray = ~np.isfinite(d) | (d <= MIN_VALID_DEPTH)
        ok = open_ray | (z[idx] <= d * (1.0 + DEPTH_TEST_RELATIVE_TOLERANCE))
        seen[idx[ok], v] = True
    vis_point, vis_image = np.nonzero(seen)
    return vis_point.astype(np.int64), vis_image.astype(np.int64)


def sparse_points_from_arrays(
    c2w: np.ndarray,
    depth_maps: np.ndarray,
    focal_px: float,
    *,
    count: int = DEFAULT_COUNT,
    seed: int = 0,
    views: Optional[Sequence[int]] = None,
    error_px: float = GROUNDTRUTH_ERROR_PX,
) -> dict[str, np.ndarray]:
    """Sparse points from poses and depth maps, in the frame and units of ``c2w`` / ``depth_maps``.

    Args:
        c2w: (N, 3, 4) OpenGL camera-to-world. depth_maps: (N, H, W) optical-axis depth, same units.
        focal_px: focal length in pixels at the depth maps' resolution.
        count: number of points (split as evenly as possible over ``views``; a view with fewer valid
            pixels gives all of them).
        seed: sampling seed (the result is a pure function of the inputs and the seed).
        views: the views to sample pixels from (default: all); visibility is computed in every view.
        error_px: the reprojection error written for every point.
    Returns:
        dict(xyz (M, 3) float64, error (M,) float64, vis_point (K,) int64, vis_image (K,) int64).
    Raises:
        DataError when the shapes disagree, ``count`` is not positive or no view has a valid depth.
    """
    c2w = np.asarray(c2w, dtype=np.float64)
    depth_maps = np.asarray(depth_maps)
    if c2w.ndim != 3 or c2w.shape[1:] != (3, 4) or depth_maps.ndim != 3 or depth_maps.shape[0] != c2w.shape[0]:
        raise DataError(f"poses {c2w.shape} and depth maps {depth_maps.shape}: expected (N, 3, 4) and (N, H, W)")
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise DataError(f"count={count!r}: expected a positive number of sparse points")
    n, height, width = depth_maps.shape
    views = list(range(n)) if views is None else [int(v) for v in views]
    if not views or min(views) < 0 or max(views) >= n:
        raise DataError(f"views={views}: expected indices in [0, {n})")
    rng = np.random.default_rng(int(seed))
    per_view = [len(part) for part in np.array_split(np.arange(int(count)), len(views))]
    xyz_parts, source_parts = [], []
    for v, k in zip(views, per_view):
        d = depth_maps[v].astype(np.float64)
        valid = np.flatnonzero(np.isfinite(d) & (d > MIN_VALID_DEPTH))
        if valid.size == 0 or k == 0:
            continue
        pick = rng.choice(valid, size=min(k, valid.size), replace=False)
        ij = np.stack([pick // width, pick % width], axis=-1)
        xyz_parts.append(unproject(c2w[v], ij, d.reshape(-1)[pick], height, width, focal_px))
        source_parts.append(np.full(pick.size, v, dtype=np.int64))
    if not xyz_parts:
        raise DataError("no view has a valid (finite, positive) depth to sample sparse points from")
    xyz = np.concatenate(xyz_parts)
    source = np.concatenate(source_parts)
    vis_point, vis_image = visibility(c2w, depth_maps, focal_px, xyz, source)
    return {
        "xyz": xyz,
        "error": np.full(xyz.shape[0], float(error_px)),
        "vis_point": vis_point,
        "vis_image": vis_image,
    }


def read_scene_depth(scene_dir: str | Path) -> tuple[np.ndarray, np.ndarray, float]:
    """Poses (N, 3, 4) OpenGL, depth maps (N, h, w) and the focal length at the depth resolution, all in
    the dataset frame and units of ``scene_dir/poses_bounds.npy`` and ``scene_dir/depth/*.npy``."""
    scene_dir = Path(scene_dir)
    array = read_poses_bounds(scene_dir / POSES_BOUNDS_FILE)
    c2w, hwf, _ = decode_poses_bounds(array)
    folder = scene_dir / DEPTH_FOLDER
    if not folder.is_dir():
        raise DataError(
            f"{folder}: folder not found; ground-truth sparse points need depth/NNN.npy per pose "
            "(built-in scenes have them; for your own photos run dofnerf-colmap and use data.sparse_points=colmap)"
        )
    files = sorted(p for p in folder.iterdir() if p.suffix == ".npy" and not p.name.startswith("."))
    if len(files) != c2w.shape[0]:
        raise DataError(f"{folder}: {len(files)} depth files for {c2w.shape[0]} poses; expected one NNN.npy per pose")
    maps = []
    for path in files:
        try:
            depth = np.squeeze(np.load(path, allow_pickle=False)).astype(np.float32)
        except Exception as exc:  # noqa: BLE001 - a corrupt user file
            raise DataError(f"{path}: cannot read ({type(exc).__name__}: {exc}); expected an (H, W) float array") from None
        if depth.ndim != 2 or (maps and depth.shape != maps[0].shape):
            raise DataError(f"{path}: depth has shape {depth.shape}; expected (H, W), the same for every pose")
        maps.append(depth)
    depth_maps = np.stack(maps)
    # depth maps may be stored at another resolution than poses_bounds' (H, W, focal)
    focal_px = float(hwf[0, 2]) * depth_maps.shape[2] / float(hwf[0, 1])
    return c2w, depth_maps, focal_px


def sparse_points_from_depth(
    scene_dir: str | Path,
    *,
    count: int = DEFAULT_COUNT,
    seed: int = 0,
    views: Optional[Sequence[int]] = None,
    error_px: float = GROUNDTRUTH_ERROR_PX,
) -> dict[str, np.ndarray]:
    """:func:`sparse_points_from_arrays` on a scene folder (dataset frame, see the module docstring)."""
    c2w, depth_maps, focal_px = read_scene_depth(scene_dir)
    return sparse_points_from_arrays(c2w, depth_maps, focal_px, count=count, seed=seed, views=views, error_px=error_px)


def write_sparse_points(path: str | Path, points: dict[str, np.ndarray]) -> Path:
    """Write ``points`` (see :func:`sparse_points_from_arrays`) as ``sparse_points.npz``, atomically."""
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez(
                handle,
                xyz=np.asarray(points["xyz"], dtype=np.float64),
                error=np.asarray(points["error"], dtype=np.float64),
                vis_point=np.asarray(points["vis_point"], dtype=np.int64),
                vis_image=np.asarray(points["vis_image"], dtype=np.int64),
            )

    return atomic_write(path, write)


def training_views(num_poses: int, holdout: int) -> list[int]:
    """The training views of a scene with ``holdout`` (as the loader splits them)."""
    train, _ = split_ids(num_poses, holdout)
    return [int(i) for i in train]


def ensure_groundtruth_points(
    scene_dir: str | Path, target: str | Path, *, count: int = DEFAULT_COUNT, seed: int = 0, holdout: int = 8
) -> Path:
    """Write ground-truth sparse points of ``scene_dir`` (sampled from its training views) to ``target``
    unless it exists; atomic, so concurrent runs at worst both compute the same file."""
    target = Path(target)
    if target.is_file():
        return target
    c2w, depth_maps, focal_px = read_scene_depth(scene_dir)
    views = training_views(c2w.shape[0], holdout)
    points = sparse_points_from_arrays(c2w, depth_maps, focal_px, count=count, seed=seed, views=views)
    return write_sparse_points(target, points)


SPARSE_POINT_SOURCES = ("none", "colmap", "groundtruth")
"""Values of the ``data.sparse_points`` config key."""

GROUNDTRUTH_FILE_PATTERN = "sparse_points_groundtruth_n{count}_s{seed}_h{holdout}.npz"
"""Ground-truth points are cached under their own name (never ``sparse_points.npz``, which is
dofnerf-colmap's), so a folder's COLMAP points and ground-truth points never mix."""


def groundtruth_points_path(scene_dir: str | Path, *, builtin: bool, count: int, seed: int, holdout: int) -> Path:
    """Where the ground-truth points of ``scene_dir`` are cached: inside a built-in scene's (generated,
    cached) folder, else in the resize cache (the user's data folder is never written)."""
    name = GROUNDTRUTH_FILE_PATTERN.format(count=int(count), seed=int(seed), holdout=int(holdout))
    scene_dir = Path(scene_dir)
    if builtin:
        return scene_dir / name
    key = hashlib.sha1(str(scene_dir.resolve()).encode()).hexdigest()[:16]
    return cache_root() / f"{scene_dir.name}-{key}" / name


def working_transform(scene_dir: str | Path, *, bd_factor: Optional[float] = 0.75, recenter: bool = True) -> tuple[float, np.ndarray]:
    """(scale, (4, 4) transform) that :func:`dofnerf.data.llff.load_scene` applies to dataset points."""
    c2w, _, bounds = decode_poses_bounds(read_poses_bounds(Path(scene_dir) / POSES_BOUNDS_FILE))
    _, _, scale, transform = normalize_scene(c2w, bounds, bd_factor, recenter)
    return float(scale), transform


def attach_sparse_points(scene, scene_dir: str | Path, source: Optional[str], *, builtin: bool,
                         count: int = DEFAULT_COUNT, seed: int = 0, holdout: int = 8):
    """Apply the ``data.sparse_points`` choice to a scene loaded from ``scene_dir`` (with load_scene's
    default bd_factor / recenter); returns the scene.

    ``none``: no sparse points (even if the folder has sparse_points.npz). ``colmap``: the folder's
    sparse_points.npz, which load_scene already read (DataError when the file is missing).
    ``groundtruth``: the depth maps projected to points (:func:`ensure_groundtruth_points`), cached.
    """
    source = "none" if source is None else str(source)
    if source not in SPARSE_POINT_SOURCES:
        raise ConfigError(f"data.sparse_points={source!r}: expected one of {', '.join(SPARSE_POINT_SOURCES)}")
    if source == "none":
        scene.sparse_points = None
    elif source == "colmap":
        if scene.sparse_points is None:
            raise DataError(
                f"{Path(scene_dir) / SPARSE_POINTS_FILE}: file not found (data.sparse_points=colmap); run "
                "dofnerf-colmap on the scene, or use data.sparse_points=groundtruth for a scene with depth maps"
            )
    else:
        path = groundtruth_points_path(scene_dir, builtin=builtin, count=count, seed=seed, holdout=holdout)
        ensure_groundtruth_points(scene_dir, path, count=count, seed=seed, holdout=holdout)
        scale, transform = working_transform(scene_dir)
        if not np.isclose(scale, scene.scale, rtol=1e-6):
            raise DataError(f"{scene_dir}: scene scale {scene.scale} differs from the recomputed {scale}")
        scene.sparse_points = read_sparse_points(path, scene.num_images, scale, transform)
    return scene
