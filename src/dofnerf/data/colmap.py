"""Structure from motion with pycolmap, written as an LLFF scene (poses_bounds.npy + sparse points).

Pipeline (CPU, every core by default): SIFT feature extraction -> exhaustive or sequential matching
-> incremental mapping -> the largest model -> undistortion into a pinhole model when the camera
model has distortion -> ``poses_bounds.npy`` (LLFF ``imgs2poses``: per-image bounds are the 0.1 and
99.9 percentiles of the depths of the sparse points the image sees; one focal length per row, so
per-image cameras keep their own) and ``sparse_points.npz`` (``xyz`` (M, 3), ``error`` (M,)
reprojection error in pixels, ``vis_point`` / ``vis_image`` (K,) one entry per observation,
``vis_xy`` (K, 2) the observed keypoint), all in the COLMAP world frame, which is the frame of the
poses in ``poses_bounds.npy``.

Input: a folder of images, a triplet scene (a folder holding ``f11/`` or ``images/f11/``, whose
all-in-focus images are used), or a video (see :mod:`dofnerf.data.video`). Images are taken in name
order. Images that do not register are left out of the written scene (a summary names them); fewer
than ``min_registered`` registered images is an error. The input is only read: everything is written
under ``out``.

Other entry points, without feature matching (:mod:`dofnerf.data.pose_import`): an existing COLMAP
sparse model, and a nerfstudio / instant-ngp ``transforms.json``; both go through
:func:`write_llff_scene` like a reconstruction.
"""

from __future__ import annotations

import math
import os
import shutil
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from dofnerf.data.layout import IMAGES_FOLDER, KIND_ALL_IN_FOCUS, POSES_BOUNDS_FILE, SPARSE_POINTS_FILE
from dofnerf.data.llff_format import encode_poses_bounds
from dofnerf.data.video import extract_video_frames
from dofnerf.errors import DataError
from dofnerf.io import atomic_path, list_images, read_image

MIN_IMAGES = 3
"""Fewest images accepted: two-view geometry plus one more view to check it."""

MIN_REGISTERED_FRACTION = 0.5
"""Default ``min_registered``: this fraction of the input images (at least MIN_IMAGES) must register."""

BOUNDS_PERCENTILES = (0.1, 99.9)
"""LLFF imgs2poses: near / far bound = these percentiles (percent) of the visible points' depths."""

MIN_POINTS_PER_IMAGE = 1
"""An image must see at least this many sparse points in front of it to get depth bounds."""

MATCHERS = ("exhaustive", "sequential")
#: ``camera_mode``: one camera for all images, one per image (its own focal length: zoom or focus
#: breathing), or ``auto``: per image when the photos' EXIF focal lengths differ, else one.
CAMERA_MODES = ("auto", "single", "per_image")

#: Distortion parameters whose absolute value is at most this count as zero (no undistortion).
DISTORTION_ZERO = 1e-9
#: A principal point further than this fraction of the image size from the centre is reported: the
#: LLFF rays assume a centred principal point.
PRINCIPAL_POINT_WARN_FRACTION = 0.01
#: Per-image focal lengths that differ by less than this fraction of their median count as equal.
FOCAL_EQUAL_FRACTION = 1e-3


@dataclass
class SfmResult:
    """What :func:`run_colmap` (or an import) wrote and measured."""

    poses_bounds_path: Path
    sparse_points_path: Optional[Path]
    image_names: list[str]
    num_points: int
    mean_reprojection_error_px: float
    seconds: float
    unregistered: list[str] = field(default_factory=list)
    undistorted: bool = False
    focal_px: list[float] = field(default_factory=list)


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
    if not images.exists():
        raise DataError(f"images={images}: not found; expected a folder of images, a triplet scene or a video file")
    if not images.is_dir():
        raise DataError(f"images={images}: not a folder of images nor a video ({', '.join(VIDEO_SUFFIXES)})")
    raise DataError(f"images={images}: no image files (nor an f11/ folder of them); expected png/jpg images")


#: File suffixes read as a video by ``dofnerf-colmap images=<file>``.
VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm")


def _say(progress: Optional[Callable[[str], None]], message: str) -> None:
    if progress is not None:
        progress(message)


def default_min_registered(num_images: int) -> int:
    """``min_registered`` when not given: MIN_REGISTERED_FRACTION of the images, at least MIN_IMAGES."""
    return max(MIN_IMAGES, int(math.ceil(MIN_REGISTERED_FRACTION * num_images)))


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


def opengl_c2w_to_colmap(c2w: np.ndarray) -> np.ndarray:
    """Inverse of :func:`colmap_to_opengl_c2w`: (N, 3, 4) OpenGL camera-to-world -> COLMAP world-to-camera."""
    rot_c2w = np.stack([c2w[:, :, 0], -c2w[:, :, 1], -c2w[:, :, 2]], axis=-1)
    rot = np.transpose(rot_c2w, (0, 2, 1))
    t = -np.einsum("nij,nj->ni", rot, c2w[:, :, 3])
    return np.concatenate([rot, t[:, :, None]], axis=-1)


def sparse_arrays(reconstruction, image_index: dict[int, int]) -> dict[str, np.ndarray]:
    """Points, errors and per-observation visibility (only observations in registered, named images;
    points seen by none of them are dropped)."""
    xyz, error, vis_point, vis_image, vis_xy = [], [], [], [], []
    images = reconstruction.images
    for _, point in sorted(reconstruction.points3D.items()):
        seen = [e for e in point.track.elements if e.image_id in image_index]
        if not seen:
            continue
        k = len(xyz)
        xyz.append(point.xyz)
        error.append(point.error)
        for element in seen:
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


def camera_has_distortion(camera) -> bool:
    """Whether a pycolmap camera has non-zero distortion parameters (pinhole models have none)."""
    extra = list(camera.extra_params_idxs()) if hasattr(camera, "extra_params_idxs") else []
    params = np.asarray(camera.params, dtype=np.float64)
    return any(abs(params[i]) > DISTORTION_ZERO for i in extra)


def undistort_options():
    """pycolmap undistortion that keeps every image's size (scale 1, no blank pixels: the border the
    distortion moves out of view is cropped), so that per-image cameras stay one image size."""
    import pycolmap

    options = pycolmap.UndistortCameraOptions()
    options.min_scale = options.max_scale = 1.0
    options.blank_pixels = 0.0
    return options


def exif_focal_lengths(files: Sequence[Path]) -> list[Optional[float]]:
    """Each photo's EXIF focal length in mm (None where the file has none)."""
    from PIL import Image

    out: list[Optional[float]] = []
    for path in files:
        value = None
        try:
            with Image.open(path) as image:
                exif = image.getexif()
                value = exif.get_ifd(0x8769).get(0x920A) or exif.get(0x920A)  # Exif IFD / FocalLength
        except Exception:  # noqa: BLE001 - a file without readable EXIF: no focal length
            value = None
        out.append(None if value is None else float(value))
    return out


def choose_camera_mode(mode: str, files: Sequence[Path]) -> str:
    """``single`` or ``per_image`` for ``camera_mode`` (``auto``: per image when EXIF focal lengths differ)."""
    if mode not in CAMERA_MODES:
        raise DataError(f"camera_mode={mode!r}: expected one of {CAMERA_MODES}")
    if mode != "auto":
        return mode
    focals = {round(f, 3) for f in exif_focal_lengths(files) if f is not None}
    return "per_image" if len(focals) > 1 else "single"


def write_llff_scene(
    out: Path,
    names: list[str],
    cam_from_world: np.ndarray,
    height: int,
    width: int,
    focal_px: np.ndarray,
    sparse: Optional[dict[str, np.ndarray]],
    *,
    write_sparse: bool = True,
    image_files: Optional[Sequence[Path]] = None,
    bounds: Optional[np.ndarray] = None,
) -> tuple[Path, Optional[Path]]:
    """Write ``out/poses_bounds.npy`` (rows in ``names`` order, bounds from ``sparse``), optionally
    ``out/sparse_points.npz`` and a copy of ``image_files`` (same order) as ``out/images/``.

    Args:
        cam_from_world: (N, 3, 4) COLMAP world-to-camera. focal_px: (N,) focal length per image.
        sparse: :func:`sparse_arrays`' dict (visibility indices into ``names``).
        bounds: (N, 2) near / far given directly (default: from ``sparse``).
    Raises:
        DataError when ``out/images`` exists with other content (never overwritten).
    """
    if bounds is None:
        bounds = depth_bounds(cam_from_world, sparse, names)
    c2w = colmap_to_opengl_c2w(cam_from_world)
    array = encode_poses_bounds(c2w, int(height), int(width), np.asarray(focal_px, dtype=np.float64), bounds)
    if image_files is not None:
        copy_images(image_files, out / IMAGES_FOLDER)
    poses_path, points_path = out / POSES_BOUNDS_FILE, out / SPARSE_POINTS_FILE
    with atomic_path(poses_path) as tmp:
        with open(tmp, "wb") as handle:
            np.save(handle, array)
    if not write_sparse or sparse is None:
        return poses_path, None
    with atomic_path(points_path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **sparse)
    return poses_path, points_path


def copy_images(files: Sequence[Path], target: Path) -> None:
    """Copy ``files`` into ``target`` (complete, renamed into place). An existing ``target`` is kept
    when it holds exactly these names, else DataError (the scene's images must match its poses)."""
    names = [Path(f).name for f in files]
    if len(set(names)) != len(names):
        raise DataError(f"{target}: two input images share a file name; expected unique names")
    if target.exists():
        existing = [p.name for p in list_images(target)] if target.is_dir() else None
        if existing == sorted(names):
            return
        raise DataError(f"{target}: exists with other images; choose a new out= folder")
    tmp = target.parent / f".{target.name}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for path in files:
        shutil.copy2(path, tmp / Path(path).name)
    os.rename(tmp, target)


def _check_out(out: Path, inputs: Sequence[Path]) -> None:
    """``out`` must not be (or lie inside) an input folder: the user's data is only read."""
    o = out.resolve()
    for folder in inputs:
        f = Path(folder).resolve()
        if o == f or f in o.parents:
            raise DataError(f"out={out}: is inside the input {folder}; choose a new folder (the input is never modified)")


def run_colmap(
    images: str | os.PathLike,
    out: str | os.PathLike,
    *,
    matcher: Optional[str] = None,
    camera_model: str = "SIMPLE_RADIAL",
    camera_mode: str = "auto",
    num_threads: int = -1,
    max_image_size: int = 1600,
    max_num_features: int = 8192,
    min_registered: Optional[int] = None,
    undistort: bool = True,
    frames: int = 60,
    copy_images: bool = True,
    seed: int = 0,
    progress: Optional[Callable[[str], None]] = print,
) -> SfmResult:
    """Run SfM on a folder of images (or a video) and write an LLFF scene into ``out``.

    Writes ``out/poses_bounds.npy``, ``out/sparse_points.npz``, ``out/colmap/`` (database, the model
    as COLMAP binary files, and ``undistorted/`` when the camera model has distortion) and, for a
    plain folder or a video, ``out/images/`` (the registered images, undistorted when needed) so that
    ``out`` loads with ``layout="llff"``. A triplet input keeps its own images: its poses are written
    only when every image registered. The input is only read.

    Args:
        matcher: exhaustive | sequential; default sequential for a video, exhaustive otherwise.
        camera_mode: see :data:`CAMERA_MODES`. num_threads: -1 = every core.
        min_registered: fewest registered images accepted (default :func:`default_min_registered`).
        undistort: undistort into a pinhole model when the estimated camera has distortion.
        frames: video input only: the number of frames sampled (the sharpest of each window).
    Raises:
        DataError with what to try: too few images, no model, too few registered images.
    """
    import pycolmap  # imported when a reconstruction runs: its native library loads in seconds

    start = time.perf_counter()
    images, out = Path(images), Path(out)
    is_video = images.is_file() and images.suffix.lower() in VIDEO_SUFFIXES
    matcher = matcher or ("sequential" if is_video else "exhaustive")
    if matcher not in MATCHERS:
        raise DataError(f"matcher={matcher!r}: expected one of {MATCHERS}")
    if min_registered is not None and int(min_registered) < MIN_IMAGES:
        raise DataError(f"min_registered={min_registered}: expected at least {MIN_IMAGES}")
    if is_video:
        folder = out / "colmap" / "frames"
        extract_video_frames(images, folder, frames, progress=progress)
        is_triplet = False
    else:
        folder = resolve_image_folder(images)
        _check_out(out, [folder])
        is_triplet = folder.name == KIND_ALL_IN_FOCUS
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
    minimum = default_min_registered(len(files)) if min_registered is None else int(min_registered)
    mode = "single" if is_video else choose_camera_mode(camera_mode, files)
    work = out / "colmap"
    for stale in ("database.db", "sparse", "undistorted"):
        if (work / stale).is_dir():
            shutil.rmtree(work / stale)
        elif (work / stale).exists():
            (work / stale).unlink()
    work.mkdir(parents=True, exist_ok=True)
    database = work / "database.db"
    pycolmap.logging.minloglevel = 3  # fatal only: our own progress lines and one DataError instead
    device = pycolmap.Device.cpu
    threads = int(num_threads) if int(num_threads) > 0 else -1

    _say(progress, f"[colmap 1/4] extracting SIFT features from {len(files)} images in {folder} "
                   f"({'one camera' if mode == 'single' else 'one camera per image'}, threads={threads if threads > 0 else 'all'})")
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = threads
    extraction.max_image_size = max_image_size
    extraction.sift.max_num_features = max_num_features
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    pycolmap.extract_features(
        database, folder, image_names=names,
        camera_mode=pycolmap.CameraMode.SINGLE if mode == "single" else pycolmap.CameraMode.PER_IMAGE,
        reader_options=reader, extraction_options=extraction, device=device,
    )

    _say(progress, f"[colmap 2/4] {matcher} matching")
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    if matcher == "exhaustive":
        pycolmap.match_exhaustive(database, matching_options=matching, device=device)
    else:
        pairing = pycolmap.SequentialPairingOptions()
        pairing.num_threads = threads
        pycolmap.match_sequential(database, matching_options=matching, pairing_options=pairing, device=device)

    _say(progress, "[colmap 3/4] incremental mapping")
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = threads
    options.min_model_size = MIN_IMAGES
    options.random_seed = seed
    registered = [0]

    def next_image() -> None:
        registered[0] += 1
        _say(progress, f"  mapping: registering image {registered[0]} beyond the initial pair ({len(files)} in all)")

    models = pycolmap.incremental_mapping(database, folder, work / "sparse", options, next_image_callback=next_image)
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
    kept = [name for name in names if name in registered_names]
    missing = [name for name in names if name not in registered_names]
    listing = f"{', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}"
    if len(kept) < minimum:
        raise DataError(
            f"{folder}: COLMAP registered {len(kept)}/{len(names)} images, fewer than min_registered={minimum} "
            f"(not registered: {listing}); try matcher=exhaustive, more overlap, or sharper photos"
        )
    if missing and is_triplet:
        raise DataError(
            f"{folder}: COLMAP registered {len(kept)}/{len(names)} images (not: {listing}); a triplet scene needs "
            "a pose for every image: remove those images from every kind folder, or add photos that bridge them"
        )
    if missing:
        _say(progress, f"registered {len(kept)}/{len(names)} images; left out (no pose): {listing}")

    _say(progress, f"[colmap 4/4] writing poses_bounds.npy and sparse points to {out}")
    model_dir = work / "sparse" / "model"
    model_dir.mkdir(parents=True, exist_ok=True)
    best.write(model_dir)
    image_folder = folder
    undistorted = False
    distorted = any(camera_has_distortion(c) for c in best.cameras.values())
    if distorted and is_triplet:
        _say(progress, "  note: a triplet scene keeps its own images, so they are not undistorted (the camera's "
                       "distortion is dropped); use camera_model=SIMPLE_PINHOLE or undistort its kind folders first")
    elif undistort and distorted:
        target = work / "undistorted"
        _say(progress, f"  undistorting {len(kept)} images into a pinhole model ({target})")
        pycolmap.undistort_images(str(target), str(model_dir), str(folder), image_names=kept,
                                  undistort_options=undistort_options())
        best = pycolmap.Reconstruction(str(target / "sparse"))
        image_folder = target / "images"
        undistorted = True
    cam_from_world, index = camera_from_world_matrices(best, kept)
    sparse = sparse_arrays(best, index)
    by_name = {image.name: image for image in best.images.values()}
    cameras = [best.cameras[by_name[name].camera_id] for name in kept]
    focal = np.array([float(c.mean_focal_length()) for c in cameras])
    heights, widths = {int(c.height) for c in cameras}, {int(c.width) for c in cameras}
    if len(heights) > 1 or len(widths) > 1:
        raise DataError(f"{folder}: the cameras have different sizes after undistortion ({sorted(widths)} x {sorted(heights)}); "
                        "try undistort=false or camera_mode=single")
    _report_principal_point(cameras, progress)
    copy = None
    if copy_images and not is_triplet:
        copy = [image_folder / name for name in kept]
    poses_path, points_path = write_llff_scene(
        out, kept, cam_from_world, heights.pop(), widths.pop(), focal, sparse, image_files=copy,
    )
    errors = sparse["error"]
    result = SfmResult(
        poses_bounds_path=poses_path,
        sparse_points_path=points_path,
        image_names=kept,
        num_points=int(errors.size),
        mean_reprojection_error_px=float(errors.mean()) if errors.size else float("nan"),
        seconds=time.perf_counter() - start,
        unregistered=missing,
        undistorted=undistorted,
        focal_px=focal.tolist(),
    )
    spread = float(np.ptp(focal) / np.median(focal))
    focal_text = (f"focal {np.median(focal):.1f} px" if spread < FOCAL_EQUAL_FRACTION
                  else f"focal {focal.min():.1f}..{focal.max():.1f} px (per image)")
    _say(
        progress,
        f"done: {len(kept)}/{len(names)} images registered, {result.num_points} points, mean reprojection error "
        f"{result.mean_reprojection_error_px:.3f} px, {focal_text}{', undistorted' if undistorted else ''}, "
        f"{result.seconds:.1f} s (model {best_id})",
    )
    return result


def _report_principal_point(cameras, progress) -> None:
    """Say when a principal point is off-centre (the LLFF rays assume the image centre)."""
    worst = 0.0
    for camera in cameras:
        cx, cy = float(camera.principal_point_x), float(camera.principal_point_y)
        worst = max(worst, abs(cx - camera.width / 2) / camera.width, abs(cy - camera.height / 2) / camera.height)
    if worst > PRINCIPAL_POINT_WARN_FRACTION:
        _say(progress, f"  note: the principal point is {100 * worst:.1f}% of the image size off-centre; the LLFF "
                       "rays assume the centre")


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
