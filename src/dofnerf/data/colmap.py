"""Structure from motion with pycolmap, written as an LLFF scene (poses_bounds.npy + sparse points).

Pipeline (CPU, single-threaded by default): SIFT feature extraction -> exhaustive or sequential
matching -> incremental mapping -> the largest model -> ``poses_bounds.npy`` (LLFF ``imgs2poses``:
per-image bounds are the 0.1 and 99.9 percentiles of the depths of the sparse points the image sees)
and ``sparse_points.npz`` (``xyz`` (M, 3), ``error`` (M,) reprojection error in pixels, ``vis_point``
/ ``vis_image`` (K,) one entry per observation, ``vis_xy`` (K, 2) the observed keypoint), all in the
COLMAP world frame, which is the frame of the poses in ``poses_bounds.npy``.

Input: a folder of images, or a triplet scene (a folder holding ``f11/`` or ``images/f11/``), whose
all-in-focus images are used. Images are taken in name order; every one must be registered (the
loader needs one pose per image).
"""

from __future__ import annotations

import os
import shutil
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from dofnerf.data.layout import IMAGES_FOLDER, KIND_ALL_IN_FOCUS, POSES_BOUNDS_FILE, SPARSE_POINTS_FILE
from dofnerf.data.llff_format import encode_poses_bounds
from dofnerf.errors import DataError
from dofnerf.io import atomic_path, list_images, read_image

MIN_IMAGES = 3
"""Fewest images accepted: two-view geometry plus one more view to check it."""

BOUNDS_PERCENTILES = (0.1, 99.9)
"""LLFF imgs2poses: near / far bound = these percentiles (percent) of the visible points' depths."""

MIN_POINTS_PER_IMAGE = 1
"""An image must see at least this many sparse points in front of it to get depth bounds."""

MATCHERS = ("exhaustive", "sequential")


@dataclass
class SfmResult:
    """What :func:`run_colmap` wrote and measured."""

    poses_bounds_path: Path
    sparse_points_path: Path
    image_names: list[str]
    num_points: int
    mean_reprojection_error_px: float
    seconds: float


#: Where an image sees only one depth (near == far), the far bound is widened to
#: ``near * (1 + THIN_BOUNDS_REL) + THIN_BOUNDS_ABS``: guards the zero-width interval that the loader
#: rejects (near must be < far).
THIN_BOUNDS_REL = 1e-3
THIN_BOUNDS_ABS = 1e-9


def resolve_image_folder(images: str | os.PathLike) -> Path:
    """The folder of images to reconstruct: ``images`` itself, or its all-in-focus ``f11`` folder."""
    images = Path(images)
    for candidate in (images / KIND_ALL_IN_FOCUS, images / IMAGES_FOLDER / KIND_ALL_IN_FOCUS, images):
        if candidate.is_dir() and list_images(candidate):
            return candidate
    if not images.is_dir():
        raise DataError(f"images={images}: folder not found; expected a folder of images or a triplet scene")
    raise DataError(f"images={images}: no image files (nor an f11/ folder of them); expected png/jpg images")


def _say(progress: Optional[Callable[[str], None]], message: str) -> None:
    if progress is not None:
        progress(message)


def camera_from_world_matrices(reconstruction, names: list[str]) -> tuple[np.ndarray, dict[int, int]]:
    """(N, 3, 4) world-to-camera [R | t] (COLMAP axes: right, down, forward) in ``names`` order, and
    a map from COLMAP image id to that order."""
    by_name = {image.name: image for image in reconstruction.images.values() if image.has_pose}
    mats, ids = [], {}
    for index, name in enumerate(names):
        image = by_name[name]
        mats.append(image.cam_from_world().matrix())
        ids[image.image_id] = index
    return np.stack(mats), ids


def colmap_to_opengl_c2w(cam_from_world: np.ndarray) -> np.ndarray:
    """(N, 3, 4) COLMAP world-to-camera -> (N, 3, 4) OpenGL camera-to-world [right, up, backwards, centre]."""
    rot = cam_from_world[:, :, :3]
    t = cam_from_world[:, :, 3]
    rot_c2w = np.transpose(rot, (0, 2, 1))  # columns: camera right, down, forward in world
    centre = -np.einsum("nij,nj->ni", rot_c2w, t)
    opengl = np.stack([rot_c2w[:, :, 0], -rot_c2w[:, :, 1], -rot_c2w[:, :, 2], centre], axis=-1)
    return opengl


def sparse_arrays(reconstruction, image_index: dict[int, int]) -> dict[str, np.ndarray]:
    """Points, errors and per-observation visibility (only observations in registered, named images)."""
    xyz, error, vis_point, vis_image, vis_xy = [], [], [], [], []
    images = reconstruction.images
    for k, (_, point) in enumerate(sorted(reconstruction.points3D.items())):
        xyz.append(point.xyz)
        error.append(point.error)
        for element in point.track.elements:
            if element.image_id in image_index:
                vis_point.append(k)
                vis_image.append(image_index[element.image_id])
                vis_xy.append(images[element.image_id].points2D[element.point2D_idx].xy)
    return {
        "xyz": np.asarray(xyz, dtype=np.float64).reshape(-1, 3),
        "error": np.asarray(error, dtype=np.float64),
        "vis_point": np.asarray(vis_point, dtype=np.int64),
        "vis_image": np.asarray(vis_image, dtype=np.int64),
        "vis_xy": np.asarray(vis_xy, dtype=np.float64).reshape(-1, 2),
    }


def depth_bounds(cam_from_world: np.ndarray, sparse: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
    """(N, 2) near / far per image from the depths of the points it sees (LLFF percentiles)."""
    bounds = np.zeros((cam_from_world.shape[0], 2))
    for i in range(cam_from_world.shape[0]):
        pts = sparse["xyz"][sparse["vis_point"][sparse["vis_image"] == i]]
        z = pts @ cam_from_world[i, :, :3].T[:, 2] + cam_from_world[i, 2, 3]
        z = z[z > 0]
        if z.size < MIN_POINTS_PER_IMAGE:
            raise DataError(
                f"{names[i]}: no sparse point in front of the camera after mapping; try more overlap between photos"
            )
        bounds[i] = np.percentile(z, BOUNDS_PERCENTILES)
        if bounds[i, 0] >= bounds[i, 1]:
            bounds[i, 1] = bounds[i, 0] * (1.0 + THIN_BOUNDS_REL) + THIN_BOUNDS_ABS  # one visible point: a thin but valid interval
    return bounds


def run_colmap(
    images: str | os.PathLike,
    out: str | os.PathLike,
    *,
    matcher: str = "exhaustive",
    camera_model: str = "SIMPLE_RADIAL",
    num_threads: int = 1,
    max_image_size: int = 1600,
    max_num_features: int = 8192,
    copy_images: bool = True,
    seed: int = 0,
    progress: Optional[Callable[[str], None]] = print,
) -> SfmResult:
    """Run SfM on a folder of images and write an LLFF scene into ``out``.

    Writes ``out/poses_bounds.npy``, ``out/sparse_points.npz``, ``out/colmap/`` (database and the
    chosen model as COLMAP binary files) and, when ``copy_images`` and ``out/images`` does not exist
    and the input is a plain folder, a copy of the images as ``out/images/`` so that ``out`` loads
    with ``layout="llff"``. The input folder is only read.

    Raises:
        DataError with what to try: too few images, no model, unregistered images.
    """
    import pycolmap  # imported when a reconstruction runs: its native library loads in seconds

    start = time.perf_counter()
    if matcher not in MATCHERS:
        raise DataError(f"matcher={matcher!r}: expected one of {MATCHERS}")
    folder = resolve_image_folder(images)
    files = list_images(folder)
    names = [p.name for p in files]
    if len(files) < MIN_IMAGES:
        raise DataError(f"{folder}: {len(files)} image(s); structure from motion needs at least {MIN_IMAGES} overlapping photos")
    shapes = {}
    for path in files:  # unreadable files: one clear error now, not a silently skipped image later
        shapes.setdefault(read_image(path).shape, path)
    if len(shapes) > 1:
        (shape_a, a), (shape_b, b) = list(shapes.items())[:2]
        raise DataError(f"{b}: size {shape_b[1]}x{shape_b[0]} differs from {a.name} ({shape_a[1]}x{shape_a[0]}); expected one camera resolution")
    out = Path(out)
    work = out / "colmap"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    database = work / "database.db"
    pycolmap.logging.minloglevel = 3  # fatal only: our own progress lines and one DataError instead
    device = pycolmap.Device.cpu

    _say(progress, f"[colmap 1/4] extracting SIFT features from {len(files)} images in {folder}")
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = num_threads
    extraction.max_image_size = max_image_size
    extraction.sift.max_num_features = max_num_features
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    pycolmap.extract_features(
        database, folder, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader, extraction_options=extraction, device=device,
    )

    _say(progress, f"[colmap 2/4] {matcher} matching")
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = num_threads
    if matcher == "exhaustive":
        pycolmap.match_exhaustive(database, matching_options=matching, device=device)
    else:
        pairing = pycolmap.SequentialPairingOptions()
        pairing.num_threads = num_threads
        pycolmap.match_sequential(database, matching_options=matching, pairing_options=pairing, device=device)

    _say(progress, "[colmap 3/4] incremental mapping")
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = num_threads
    options.min_model_size = MIN_IMAGES
    options.random_seed = seed
    registered = [0]

    def next_image() -> None:
        registered[0] += 1
        _say(progress, f"  mapping: registering image {registered[0]} beyond the initial pair ({len(files)} in all)")

    models = pycolmap.incremental_mapping(database, folder, work, options, next_image_callback=next_image)
    if not models:
        raise DataError(
            f"{folder}: COLMAP found no model (too few feature matches between the images); try "
            "matcher=exhaustive, more overlap between photos, more texture, or sharper (all-in-focus) images"
        )
    ranked = sorted(models.items(), key=lambda kv: kv[1].num_reg_images(), reverse=True)
    best_id, best = ranked[0]
    if len(models) > 1:
        sizes = ", ".join(str(m.num_reg_images()) for _, m in ranked)
        message = (
            f"COLMAP split {folder} into {len(models)} models ({sizes} images); using the largest. "
            "Images outside it have no pose: try matcher=exhaustive or photos with more overlap"
        )
        warnings.warn(message, stacklevel=2)
        _say(progress, "warning: " + message)
    registered_names = {image.name for image in best.images.values() if image.has_pose}
    missing = [name for name in names if name not in registered_names]
    if missing:
        raise DataError(
            f"{folder}: COLMAP registered {len(names) - len(missing)}/{len(names)} images (not: "
            f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}); every image needs a pose: try "
            "matcher=exhaustive, remove those images, or add photos that bridge them"
        )

    _say(progress, f"[colmap 4/4] writing poses_bounds.npy and sparse points to {out}")
    model_dir = work / "sparse" / "model"
    model_dir.mkdir(parents=True, exist_ok=True)
    best.write(model_dir)
    cam_from_world, index = camera_from_world_matrices(best, names)
    sparse = sparse_arrays(best, index)
    bounds = depth_bounds(cam_from_world, sparse, names)
    camera = next(iter(best.cameras.values()))
    focal_px = float(camera.mean_focal_length())
    c2w = colmap_to_opengl_c2w(cam_from_world)
    array = encode_poses_bounds(c2w, int(camera.height), int(camera.width), focal_px, bounds)
    poses_path, points_path = out / POSES_BOUNDS_FILE, out / SPARSE_POINTS_FILE
    with atomic_path(poses_path) as tmp:
        with open(tmp, "wb") as handle:
            np.save(handle, array)
    with atomic_path(points_path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **sparse)
    if copy_images and folder.resolve() != (out / IMAGES_FOLDER).resolve() and not (out / IMAGES_FOLDER).exists():
        is_triplet = folder.name == KIND_ALL_IN_FOCUS
        if not is_triplet:
            target = out / IMAGES_FOLDER
            target.mkdir()
            for path in files:
                shutil.copy2(path, target / path.name)
    errors = sparse["error"]
    result = SfmResult(
        poses_bounds_path=poses_path,
        sparse_points_path=points_path,
        image_names=names,
        num_points=int(errors.size),
        mean_reprojection_error_px=float(errors.mean()) if errors.size else float("nan"),
        seconds=time.perf_counter() - start,
    )
    _say(
        progress,
        f"done: {len(names)} images, {result.num_points} points, mean reprojection error "
        f"{result.mean_reprojection_error_px:.3f} px, {result.seconds:.1f} s (model {best_id})",
    )
    return result


def umeyama(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity (s, R, t) with target ~ s R source + t (Umeyama 1991).

    Args:
        source, target: (N, 3) corresponding points, N >= 3.
    """
    mu_s, mu_t = source.mean(0), target.mean(0)
    xs, xt = source - mu_s, target - mu_t
    cov = xt.T @ xs / source.shape[0]
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1
    rot = u @ sign @ vt
    var_s = (xs**2).sum() / source.shape[0]
    scale = float(np.trace(np.diag(d) @ sign) / var_s)
    return scale, rot, mu_t - scale * rot @ mu_s
