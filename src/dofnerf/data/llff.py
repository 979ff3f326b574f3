"""Scene loaders: the DoF-NeRF triplet layout and the plain LLFF layout, as :class:`SceneData`.

On-disk layouts (``factor`` 1 means ``images/``, otherwise ``images_<factor>/``)::

    triplet:  root/poses_bounds.npy  root/images_<f>/{f11, f4_obj, f4_bak}/<one file per pose>
    llff:     root/poses_bounds.npy  root/images_<f>/<one file per pose>

Optional extras read when present (written by the built-in scene generator and by ``dofnerf-colmap``):

- ``lens_truth.json``: the ground-truth lens of every image (see :func:`read_lens_truth`);
- ``depth/NNN.npy``: per-pose (H, W) depth along the camera axis at full resolution, dataset units;
- ``sparse_points.npz``: COLMAP points (``xyz``, ``error``, ``vis_point``, ``vis_image``) in the
  frame of the poses in ``poses_bounds.npy`` (see :mod:`dofnerf.data.colmap`).

LLFF conventions as the LLFF and DoF-NeRF reference loaders use them: poses are turned into
OpenGL axes [right, up, backwards]; the scene is scaled by ``1 / (bd_factor * min near bound)`` so
that the nearest content sits at ``1 / bd_factor`` and the NDC near plane is 1; then the poses are
recentred on their average pose (``recenter_poses``). ``SceneData.scale`` is the scale factor, so
``length_dataset = length_working / scale``.

Splits: test views are the global indices ``i`` with ``i % holdout == 0`` (the reference code's
``llffhold``), so index 0 is always a test view and every positive ``holdout`` gives at least one test
view; a holdout that leaves no training view (``holdout == 1`` or a single image) is a DataError.
Test views are evaluated against the all-in-focus ``f11`` image. Training mix ``"alternate"``:
``f4_bak`` (background-focused) for odd global index, ``f4_obj`` (foreground-focused) for even.

The user's data is never modified: the only thing ever written next to the data is a missing
``images_<factor>/`` folder (complete, renamed into place atomically), and only when the data folder
is writable (its permission bits are respected even when running as root); otherwise the resized
images go to a cache folder (``$DOFNERF_CACHE`` or ``~/.cache/dofnerf/resized``).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import tempfile
import warnings
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from dofnerf.data.layout import (
    DEPTH_FOLDER,
    KIND_ALL_IN_FOCUS,
    KINDS,
    LAYOUTS,
    LENS_TRUTH_FILE,
    POSES_BOUNDS_FILE,
    SPARSE_POINTS_FILE,
    TRAIN_MIXES,
    image_folder_name,
    training_kind,
)
from dofnerf.data.llff_format import POSES_BOUNDS_COLUMNS, decode_poses_bounds
from dofnerf.data.scene import LensTruth, SceneData
from dofnerf.dof.units import K_from_dataset, disparity_from_dataset
from dofnerf.errors import DataError
from dofnerf.io import list_images, read_image, read_user_json, write_png

NDC_NEAR_WORKING = 1.0
"""NDC near plane in working units after the LLFF rescaling (content starts at 1 / bd_factor > 1)."""

POSE_ORTHONORMAL_TOLERANCE = 1e-2
"""Largest |R^T R - I| entry accepted for a pose rotation: guards against garbage or scaled rotations
in poses_bounds.npy (COLMAP output is orthonormal to ~1e-7; the float32 round trip to ~1e-6)."""

FOCAL_SPREAD_WARN = 1e-3
"""Per-image focal lengths (poses_bounds.npy's hwf column) that differ by more than this fraction of
their median are reported: the loader's rays use one focal length, the median."""

RECENTER_MIN_NORM = 1e-12
"""Smallest norm of the summed viewing / up axes accepted when building the average pose: guards the
normalisation in :func:`average_pose` (cameras looking in exactly cancelling directions)."""


# --------------------------------------------------------------------------------------------------
# poses_bounds.npy


def read_poses_bounds(path: str | os.PathLike) -> np.ndarray:
    """Read and validate ``poses_bounds.npy``.

    Returns:
        (N, 17) float64 array.
    Raises:
        DataError naming the file for: missing, unreadable or truncated file, wrong shape, NaN/inf,
        non-positive or unordered bounds, non-positive H/W/focal, non-orthonormal rotations.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: file not found; expected an LLFF poses_bounds.npy (N x 17 float array)")
    try:
        array = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - any numpy failure here is a corrupt user file
        raise DataError(
            f"{path}: cannot read ({type(exc).__name__}: {exc}); expected an (N, 17) float array saved with np.save"
        ) from None
    return validate_poses_bounds(array, source=str(path))


def validate_poses_bounds(array: np.ndarray, source: str = POSES_BOUNDS_FILE) -> np.ndarray:
    """Check an in-memory poses_bounds array (see :func:`read_poses_bounds`); returns it as float64."""
    if not isinstance(array, np.ndarray) or array.dtype.kind not in "fiu":
        raise DataError(f"{source}: holds {getattr(array, 'dtype', type(array))}; expected a float array of shape (N, 17)")
    if array.ndim != 2 or array.shape[1] != POSES_BOUNDS_COLUMNS or array.shape[0] < 1:
        raise DataError(f"{source}: has shape {tuple(array.shape)}; expected (N, {POSES_BOUNDS_COLUMNS}) with N >= 1")
    array = array.astype(np.float64)
    bad = ~np.isfinite(array)
    if bad.any():
        row, col = (int(v) for v in np.argwhere(bad)[0])
        what = "bounds" if col >= 15 else ("hwf" if col % 5 == 4 else "pose")
        raise DataError(f"{source}: row {row} column {col} ({what}) is {array[row, col]}; expected finite numbers")
    c2w, hwf, bounds = decode_poses_bounds(array)
    if (bounds <= 0).any():
        row = int(np.argwhere((bounds <= 0).any(axis=1))[0, 0])
        raise DataError(
            f"{source}: row {row} has bounds near={bounds[row, 0]:g}, far={bounds[row, 1]:g}; expected positive depth bounds"
        )
    if (bounds[:, 0] >= bounds[:, 1]).any():
        row = int(np.argwhere(bounds[:, 0] >= bounds[:, 1])[0, 0])
        raise DataError(
            f"{source}: row {row} has bounds near={bounds[row, 0]:g} >= far={bounds[row, 1]:g}; expected near < far"
        )
    if (hwf <= 0).any():
        row = int(np.argwhere((hwf <= 0).any(axis=1))[0, 0])
        raise DataError(f"{source}: row {row} has (H, W, focal) = {tuple(hwf[row])}; expected positive values")
    rot = c2w[:, :, :3]
    err = np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)).max(axis=(1, 2))
    if (err > POSE_ORTHONORMAL_TOLERANCE).any():
        row = int(np.argmax(err))
        raise DataError(
            f"{source}: row {row} has a rotation that is not orthonormal (|R^T R - I| = {err[row]:.3g}); "
            "expected camera-to-world rotations"
        )
    return array


# --------------------------------------------------------------------------------------------------
# LLFF pose math (float64 numpy, pure)


def _normalize(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v)
    if norm < RECENTER_MIN_NORM:
        raise DataError("poses_bounds.npy: camera axes cancel out, cannot build the average pose; disable recenter")
    return v / norm


def view_matrix(back: np.ndarray, up: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(3, 4) camera-to-world [right, up, backwards, centre] from a backwards axis and an up hint."""
    z = _normalize(back)
    x = _normalize(np.cross(up, z))
    y = _normalize(np.cross(z, x))
    return np.stack([x, y, z, centre], axis=1)


def average_pose(c2w: np.ndarray) -> np.ndarray:
    """LLFF ``poses_avg``: (N, 3, 4) OpenGL camera-to-world -> (3, 4) average pose."""
    centre = c2w[:, :, 3].mean(axis=0)
    return view_matrix(c2w[:, :, 2].sum(axis=0), c2w[:, :, 1].sum(axis=0), centre)


def recenter_transform(c2w: np.ndarray) -> np.ndarray:
    """(4, 4) world-to-average-pose transform that LLFF's ``recenter_poses`` applies."""
    avg = np.eye(4)
    avg[:3, :4] = average_pose(c2w)
    return np.linalg.inv(avg)


def apply_transform(transform: np.ndarray, c2w: np.ndarray) -> np.ndarray:
    """(4, 4) rigid transform applied to (N, 3, 4) camera-to-world poses."""
    n = c2w.shape[0]
    full = np.concatenate([c2w, np.broadcast_to(np.array([0, 0, 0, 1.0]), (n, 1, 4))], axis=1)
    return (transform[None] @ full)[:, :3, :4]


def normalize_scene(
    c2w: np.ndarray, bounds: np.ndarray, bd_factor: Optional[float], recenter: bool
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """LLFF rescale (by ``1 / (bd_factor * min near)``) then recentre.

    Args:
        c2w: (N, 3, 4) OpenGL camera-to-world, dataset units. bounds: (N, 2) dataset units.
    Returns:
        c2w (N, 3, 4) and bounds (N, 2) in working units, scale (working per dataset unit), and the
        (4, 4) transform taking scaled dataset points to working points (identity without recenter).
    """
    scale = 1.0 if not bd_factor else 1.0 / (float(bounds.min()) * float(bd_factor))
    c2w = c2w.copy()
    c2w[:, :, 3] *= scale
    bounds = bounds * scale
    transform = recenter_transform(c2w) if recenter else np.eye(4)
    if recenter:
        c2w = apply_transform(transform, c2w)
    return c2w, bounds, scale, transform


def split_ids(num_images: int, holdout: int) -> tuple[np.ndarray, np.ndarray]:
    """(train_ids, test_ids) int64: test views are ``i % holdout == 0``.

    Raises DataError when ``holdout`` is not a positive int or no training view is left.
    """
    if isinstance(holdout, bool) or not isinstance(holdout, (int, np.integer)) or holdout < 1:
        raise DataError(f"holdout={holdout!r}: expected a positive int (every holdout-th image is a test view)")
    ids = np.arange(num_images, dtype=np.int64)
    test = ids[ids % holdout == 0]
    train = ids[ids % holdout != 0]
    if train.size == 0:
        raise DataError(
            f"holdout={holdout} with {num_images} image(s) leaves no training view; expected holdout >= 2 and >= 2 images"
        )
    return train, test


# --------------------------------------------------------------------------------------------------
# images, resizing and the resize cache


def check_factor(factor: object) -> int:
    if isinstance(factor, bool) or not isinstance(factor, (int, np.integer)) or factor < 1:
        raise DataError(f"factor={factor!r}: expected a positive int (1 = images/, n = images_n/) or auto")
    return int(factor)


def load_image_folder(folder: Path) -> tuple[torch.Tensor, list[Path]]:
    """All images of a folder, sorted by name, as (N, H, W, 3) float32; DataError on empty / mixed sizes."""
    if not folder.is_dir():
        raise DataError(f"{folder}: folder not found; expected a folder of images")
    files = list_images(folder)
    if not files:
        raise DataError(f"{folder}: no image files; expected one image per pose (png, jpg, ...)")
    arrays = []
    for path in files:
        array = read_image(path)
        if arrays and array.shape != arrays[0].shape:
            raise DataError(
                f"{path}: size {array.shape[1]}x{array.shape[0]} differs from {files[0].name} "
                f"({arrays[0].shape[1]}x{arrays[0].shape[0]}); expected one resolution per folder"
            )
        arrays.append(array)
    return torch.from_numpy(np.stack(arrays)), files


def area_resize(images: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(N, H, W, C) -> (N, height, width, C) by area averaging (antialiased downsampling)."""
    out = F.interpolate(images.permute(0, 3, 1, 2), size=(height, width), mode="area")
    return out.permute(0, 2, 3, 1).contiguous()


def folder_writable(folder: Path) -> bool:
    """Whether we may add a folder inside ``folder``: write permission bits and os.access both allow it.

    The permission bits are checked explicitly so that a read-only data folder stays untouched even
    for root (for whom ``os.access`` always says yes).
    """
    try:
        mode = folder.stat().st_mode
    except OSError:
        return False
    return bool(mode & stat.S_IWUSR) and os.access(folder, os.W_OK | os.X_OK)


def cache_root() -> Path:
    """Root of the resize cache: ``$DOFNERF_CACHE`` or ``~/.cache/dofnerf/resized``."""
    env = os.environ.get("DOFNERF_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "dofnerf" / "resized"


def _cache_folder(root: Path, factor: int) -> Path:
    """Cache folder for ``root``'s images at ``factor``: keyed by the absolute path and the name, size
    and modification time of every source image, so edited source images are resized afresh."""
    digest = hashlib.sha1(str(root.resolve()).encode())
    source = root / "images"
    for dirpath, dirnames, filenames in sorted(os.walk(source)) if source.is_dir() else []:
        dirnames.sort()
        for name in sorted(filenames):
            info = (Path(dirpath) / name).stat()
            digest.update(f"{os.path.relpath(dirpath, source)}/{name}:{info.st_size}:{info.st_mtime_ns};".encode())
    return cache_root() / f"{root.name}-{digest.hexdigest()[:16]}" / f"images_{factor}"


def _resize_tree(source: Path, target: Path, factor: int, subfolders: Sequence[str]) -> None:
    """Write ``target`` (complete, atomically renamed into place) with every image of ``source`` resized.

    One image is decoded at a time (a folder of full-size photos never sits in memory at once); every
    image of a folder must have the first one's size."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        for sub in subfolders:
            folder = source / sub if sub else source
            if not folder.is_dir():
                raise DataError(f"{folder}: folder not found; expected a folder of images")
            files = list_images(folder)
            if not files:
                raise DataError(f"{folder}: no image files; expected one image per pose (png, jpg, ...)")
            out_dir = tmp / sub if sub else tmp
            out_dir.mkdir(parents=True, exist_ok=True)
            first = None
            for path in files:
                array = read_image(path)
                if first is None:
                    first = array.shape
                    h, w = first[0] // factor, first[1] // factor
                    if h < 1 or w < 1:
                        raise DataError(f"{path}: too small ({first[1]}x{first[0]}) for factor={factor}")
                elif array.shape != first:
                    raise DataError(
                        f"{path}: size {array.shape[1]}x{array.shape[0]} differs from {files[0].name} "
                        f"({first[1]}x{first[0]}); expected one resolution per folder"
                    )
                small = area_resize(torch.from_numpy(array)[None], h, w)[0].numpy()
                write_png(out_dir / (path.stem + ".png"), small)
        try:
            os.rename(tmp, target)
        except OSError:
            if not target.is_dir():  # lost a race with another loader: theirs is as good as ours
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


#: Bytes per decoded pixel of a loaded image set: RGB float32.
BYTES_PER_PIXEL = 3 * 4
#: Largest factor ``factor=auto`` tries before giving up.
MAX_AUTO_FACTOR = 64


def image_sets(layout: str, aif_folder: Optional[str | os.PathLike] = None) -> int:
    """How many full image sets (one image per pose) the loader holds in memory: the triplet layout's
    three kinds, or the LLFF folder (plus its all-in-focus folder), plus the assembled view stack."""
    return (len(KINDS) if layout == "triplet" else 1 + (aif_folder is not None)) + 1


def auto_factor(height: int, width: int, num_images: int, sets: int, budget_mb: float) -> int:
    """Smallest integer factor f whose decoded images, ``num_images * sets * (height // f) *
    (width // f) * BYTES_PER_PIXEL`` bytes, fit ``budget_mb`` (MiB). DataError when none up to
    MAX_AUTO_FACTOR does."""
    if not budget_mb > 0:
        raise DataError(f"data.max_image_memory_mb={budget_mb!r}: expected a positive number of MiB")
    budget = float(budget_mb) * 2**20
    for f in range(1, MAX_AUTO_FACTOR + 1):
        if num_images * sets * (height // f) * (width // f) * BYTES_PER_PIXEL <= budget:
            return f
    raise DataError(
        f"data.max_image_memory_mb={budget_mb}: {num_images} images of {width}x{height} do not fit even at factor "
        f"{MAX_AUTO_FACTOR}; raise the budget"
    )


def resolve_factor(root: Path, factor: object, layout: str, budget_mb: float,
                   aif_folder: Optional[str | os.PathLike] = None) -> int:
    """``factor`` as an int: itself, or for ``"auto"`` :func:`auto_factor` of the poses' full size
    (poses_bounds.npy's H, W) and the number of poses."""
    if factor != "auto":
        return check_factor(factor)
    array = read_poses_bounds(root / POSES_BOUNDS_FILE)
    _, hwf, _ = decode_poses_bounds(array)
    height, width = int(round(hwf[0, 0])), int(round(hwf[0, 1]))
    return auto_factor(height, width, array.shape[0], image_sets(layout, aif_folder), float(budget_mb))


def resolve_image_root(root: Path, factor: int, subfolders: Sequence[str]) -> Path:
    """The folder holding the images for ``factor``: ``images_<factor>/`` (or ``images/`` for 1).

    When that folder does not exist it is made by area-resizing ``images/``: next to the data if the
    data folder is writable, otherwise in the cache (reused by later loads).
    """
    name = image_folder_name(factor)
    direct = root / name
    if direct.is_dir() or factor == 1:
        return direct
    source = root / "images"
    if not source.is_dir():
        raise DataError(f"{direct}: folder not found, and no {source} to resize from; expected {name}/ or images/")
    cached = _cache_folder(root, factor)
    if cached.is_dir():
        return cached
    target = direct if folder_writable(root) else cached
    _resize_tree(source, target, factor, subfolders)
    return target


# --------------------------------------------------------------------------------------------------
# optional extras


def read_lens_truth(path: Path, num_poses: int) -> list[dict[str, LensTruth]]:
    """Parse ``lens_truth.json`` into, per pose, ``{kind: LensTruth}`` in dataset units.

    Accepted shapes (all numbers in the units of the poses in poses_bounds.npy):

    - ``{"images": [entry, ...]}`` or a bare list of entries, each entry with ``index`` (pose index;
      ``image`` / ``pose_index`` also accepted) and ``kind``, plus the lens fields;
    - a list with one item per pose (or ``{"images": [...]}``) mapping ``kind -> lens fields``.

    Lens fields: ``K_px_per_disparity`` and ``focus_disparity``; when missing they are derived from
    ``focal_px``, ``aperture_diameter`` (K = focal_px * D / 2) and ``focus_distance`` (1 / distance).
    """
    raw = read_user_json(path, "JSON with per-image lens values")
    items = raw.get("images", raw.get("lens", None)) if isinstance(raw, dict) else raw
    if not isinstance(items, list):
        raise DataError(f"{path}: expected a list of per-image entries (or {{'images': [...]}})")
    table: list[dict[str, LensTruth]] = [{} for _ in range(num_poses)]

    def lens(entry: dict, kind: str) -> LensTruth:
        if not isinstance(entry, dict):
            raise DataError(f"{path}: entry {entry!r} is not an object; expected lens fields")
        K = entry.get("K_px_per_disparity")
        if K is None and entry.get("focal_px") is not None and entry.get("aperture_diameter") is not None:
            K = float(entry["focal_px"]) * float(entry["aperture_diameter"]) / 2.0
        fd = entry.get("focus_disparity")
        if fd is None and entry.get("focus_distance"):
            fd = 1.0 / float(entry["focus_distance"])
        for key, value in (("K_px_per_disparity", K), ("focus_disparity", fd)):
            if value is not None and not np.isfinite(float(value)):
                raise DataError(f"{path}: {key}={value} for a {kind} image; expected a finite number")
        return LensTruth(
            K_px_per_disparity=None if K is None else float(K),
            focus_disparity=None if fd is None else float(fd),
            kind=kind,
        )

    flat = all(isinstance(e, dict) and "kind" in e for e in items)
    if flat:
        for entry in items:
            index = entry.get("index", entry.get("image", entry.get("pose_index")))
            if not isinstance(index, int) or not 0 <= index < num_poses:
                raise DataError(f"{path}: entry index {index!r}; expected an int pose index in [0, {num_poses})")
            table[index][str(entry["kind"])] = lens(entry, str(entry["kind"]))
    else:
        if len(items) != num_poses:
            raise DataError(f"{path}: {len(items)} entries for {num_poses} poses; expected one per pose")
        for index, per_pose in enumerate(items):
            if not isinstance(per_pose, dict):
                raise DataError(f"{path}: entry {index} is {type(per_pose).__name__}; expected {{kind: lens fields}}")
            for kind, entry in per_pose.items():
                if kind in KINDS:
                    table[index][kind] = lens(entry, kind)
    return table


def read_depth_folder(folder: Path, num_poses: int, height: int, width: int) -> torch.Tensor:
    """``depth/*.npy`` (sorted) -> (N, height, width) float32 dataset units, resampled by nearest pixel."""
    files = sorted(p for p in folder.iterdir() if p.suffix == ".npy" and not p.name.startswith("."))
    if len(files) != num_poses:
        raise DataError(f"{folder}: {len(files)} depth files for {num_poses} poses; expected one NNN.npy per pose")
    maps = []
    for path in files:
        try:
            depth = np.load(path, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001
            raise DataError(f"{path}: cannot read ({type(exc).__name__}: {exc}); expected an (H, W) float array") from None
        depth = np.squeeze(np.asarray(depth, dtype=np.float32))
        if depth.ndim != 2:
            raise DataError(f"{path}: depth has shape {depth.shape}; expected (H, W)")
        if depth.shape != (height, width):
            ys = ((np.arange(height) + 0.5) * depth.shape[0] / height).astype(np.int64)
            xs = ((np.arange(width) + 0.5) * depth.shape[1] / width).astype(np.int64)
            depth = depth[ys][:, xs]
        maps.append(depth)
    return torch.from_numpy(np.stack(maps))


def read_sparse_points(path: Path, num_poses: int, scale: float, transform: np.ndarray) -> dict:
    """``sparse_points.npz`` -> SceneData.sparse_points in working units.

    The file holds ``xyz`` (M, 3) in the poses' dataset frame, ``error`` (M,) pixels, and the
    visibility as parallel arrays ``vis_point`` (K,) point index and ``vis_image`` (K,) pose index.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            xyz = np.asarray(data["xyz"], dtype=np.float64)
            error = np.asarray(data["error"], dtype=np.float64)
            vis_point = np.asarray(data["vis_point"], dtype=np.int64)
            vis_image = np.asarray(data["vis_image"], dtype=np.int64)
    except Exception as exc:  # noqa: BLE001
        raise DataError(
            f"{path}: cannot read ({type(exc).__name__}: {exc}); expected npz with xyz, error, vis_point, vis_image"
        ) from None
    m = xyz.shape[0] if xyz.ndim == 2 else -1
    if xyz.ndim != 2 or xyz.shape[1] != 3 or error.shape != (m,) or vis_point.shape != vis_image.shape:
        raise DataError(f"{path}: xyz {xyz.shape}, error {error.shape}; expected (M, 3), (M,) and equal-length visibility")
    if not (np.isfinite(xyz).all() and np.isfinite(error).all()):
        raise DataError(f"{path}: NaN or inf in xyz / error; expected finite values")
    if vis_point.size and (vis_point.min() < 0 or vis_point.max() >= m or vis_image.min() < 0 or vis_image.max() >= num_poses):
        raise DataError(f"{path}: visibility indices out of range (points < {m}, images < {num_poses})")
    working = xyz * scale
    working = working @ transform[:3, :3].T + transform[:3, 3]
    visibility = [np.sort(vis_point[vis_image == i]) for i in range(num_poses)]
    return {
        "xyz": torch.from_numpy(working.astype(np.float32)),
        "error": torch.from_numpy(error.astype(np.float32)),
        "visibility": [torch.from_numpy(v) for v in visibility],
    }


def lens_truth_working(scene: SceneData) -> Optional[list[dict[str, Optional[float]]]]:
    """SceneData.lens_truth (dataset units) converted to working units, per image.

    ``K_working = K_dataset * scale`` and ``focus_disparity_working = focus_disparity_dataset / scale``
    (see :mod:`dofnerf.data.scene`); the defocus radius K (d - d_F) is the same in both unit systems.
    """
    if scene.lens_truth is None:
        return None
    out = []
    for truth in scene.lens_truth:
        out.append(
            {
                "kind": truth.kind,
                "K_px_per_disparity": (None if truth.K_px_per_disparity is None
                                       else K_from_dataset(truth.K_px_per_disparity, scene.scale)),
                "focus_disparity": (None if truth.focus_disparity is None
                                    else disparity_from_dataset(truth.focus_disparity, scene.scale)),
            }
        )
    return out


# --------------------------------------------------------------------------------------------------
# the loader


def load_scene(
    root: str | os.PathLike,
    *,
    layout: str = "triplet",
    factor: int = 1,
    holdout: int = 8,
    train_mix: str = "alternate",
    bd_factor: Optional[float] = 0.75,
    ndc: bool = True,
    recenter: bool = True,
    name: Optional[str] = None,
    llff_kind: str = KIND_ALL_IN_FOCUS,
    aif_folder: Optional[str | os.PathLike] = None,
    sharp_every: Optional[int] = None,
    photos_sharp: bool = True,
) -> SceneData:
    """Load a scene folder into working units.

    Args:
        root: the scene folder (holds poses_bounds.npy).
        layout: ``"triplet"`` (images_<f>/{f11, f4_obj, f4_bak}) or ``"llff"`` (one images_<f>/).
        factor: downsampling factor; the images_<factor>/ folder is made by area resize when missing.
        holdout: test views are the indices ``i % holdout == 0``.
        train_mix: triplet layout only: ``alternate`` (f4_bak odd, f4_obj even), or one kind for all.
        bd_factor: LLFF rescaling (nearest bound -> 1 / bd_factor); None or 0 keeps dataset units.
        ndc: generate NDC rays (forward-facing scenes). recenter: LLFF pose recentering.
        name: scene name (default: the folder name).
        (ndc_near is 1.0 with rescaling, as LLFF; without it, the nearest bound.)
        llff_kind: llff layout only: the capture kind its images are (default all-in-focus ``f11``).
        aif_folder: llff layout only: optional folder (relative to root or absolute) of all-in-focus
            images, one per pose, used as test targets and ``aif_images``; default: the image itself.
        sharp_every: llff layout only: images ``i % sharp_every == 0`` are sharp (all-in-focus) photos
            and are the test views (Deblur-NeRF's split); ``holdout`` must equal it.
        photos_sharp: llff layout without ``aif_folder`` / ``sharp_every``: whether the photos
            themselves are all-in-focus (false for shallow-DoF photos: the held-out views then have
            no sharp reference, which ``extras["reference"]`` records).
    Returns:
        SceneData; ``extras`` holds ``reference`` (what held-out views are scored against) and
        ``recenter_transform`` ((4, 4): scaled dataset points -> working points); it may hold ``depth`` ((N, H, W) working units), ``files`` (per kind,
        the image paths), ``bounds`` ((N, 2) working units) and ``image_folder``.
    Raises:
        DataError (one message naming the file or value) for every bad-input case.
    """
    root = Path(root)
    if layout not in LAYOUTS:
        raise DataError(f"layout={layout!r}: expected one of {LAYOUTS}")
    if train_mix not in TRAIN_MIXES:
        raise DataError(f"train_mix={train_mix!r}: expected one of {TRAIN_MIXES}")
    if layout == "llff" and llff_kind not in KINDS:
        raise DataError(f"llff_kind={llff_kind!r}: expected one of {KINDS}")
    if bd_factor is not None and (not np.isfinite(float(bd_factor)) or float(bd_factor) < 0):
        raise DataError(f"bd_factor={bd_factor!r}: expected a positive number (or 0 / None for no rescaling)")
    factor = check_factor(factor)
    if not root.is_dir():
        raise DataError(f"{root}: scene folder not found")
    array = read_poses_bounds(root / POSES_BOUNDS_FILE)
    n = array.shape[0]
    train_ids, test_ids = split_ids(n, holdout)

    # --- images
    subfolders: list[str] = list(KINDS) if layout == "triplet" else [""]
    image_root = resolve_image_root(root, factor, subfolders)
    per_kind: dict[str, torch.Tensor] = {}
    files: dict[str, list[str]] = {}
    if layout == "triplet":
        for kind in KINDS:
            folder = image_root / kind
            if not folder.is_dir():
                raise DataError(f"{folder}: folder not found; the triplet layout expects {image_root}/{{f11,f4_obj,f4_bak}}")
        counts = {kind: len(list_images(image_root / kind)) for kind in KINDS}
        if len(set(counts.values())) != 1:
            raise DataError(
                f"{image_root}: triplet folders have unequal lengths {counts}; expected one image per pose in each"
            )
        for kind in KINDS:
            stack, paths = load_image_folder(image_root / kind)
            per_kind[kind] = stack
            files[kind] = [str(p) for p in paths]
        shapes = {kind: tuple(stack.shape[1:3]) for kind, stack in per_kind.items()}
        if len(set(shapes.values())) != 1:
            raise DataError(f"{image_root}: triplet folders have different resolutions {shapes}; expected one resolution")
        count_folder, count = image_root / KIND_ALL_IN_FOCUS, counts[KIND_ALL_IN_FOCUS]
    else:
        stack, paths = load_image_folder(image_root)
        per_kind[llff_kind] = stack
        files[llff_kind] = [str(p) for p in paths]
        count_folder, count = image_root, stack.shape[0]
        if aif_folder is not None:
            aif_path = Path(aif_folder) if Path(aif_folder).is_absolute() else root / aif_folder
            aif_stack, aif_paths = load_image_folder(aif_path)
            if aif_stack.shape != stack.shape:
                raise DataError(
                    f"{aif_path}: {aif_stack.shape[0]} images of {aif_stack.shape[2]}x{aif_stack.shape[1]}; expected "
                    f"{stack.shape[0]} of {stack.shape[2]}x{stack.shape[1]} like {image_root}"
                )
            per_kind[KIND_ALL_IN_FOCUS] = aif_stack
            files[KIND_ALL_IN_FOCUS] = [str(p) for p in aif_paths]
    if count != n:
        raise DataError(
            f"{root / POSES_BOUNDS_FILE}: {n} rows but {count} images in {count_folder}; expected one row per image"
        )
    height, width = int(next(iter(per_kind.values())).shape[1]), int(next(iter(per_kind.values())).shape[2])

    # --- poses
    c2w, hwf, bounds = decode_poses_bounds(array)
    focal_px = float(np.median(hwf[:, 2])) / factor
    focal_spread = float(np.ptp(hwf[:, 2]) / np.median(hwf[:, 2]))
    if focal_spread > FOCAL_SPREAD_WARN:
        warnings.warn(
            f"{root / POSES_BOUNDS_FILE}: focal lengths differ by {100 * focal_spread:.2f}% between images "
            f"({hwf[:, 2].min():.1f}..{hwf[:, 2].max():.1f} px); rays use one focal length, the median", stacklevel=2
        )
    with np.errstate(over="ignore", invalid="ignore"):
        c2w, bounds, scale, transform = normalize_scene(c2w, bounds, bd_factor, recenter)
    with np.errstate(over="ignore", invalid="ignore"):
        finite = (
            np.isfinite(scale)
            and np.isfinite(c2w.astype(np.float32)).all()
            and np.isfinite(bounds.astype(np.float32)).all()
            and np.isfinite(transform).all()
        )
    if not finite:
        raise DataError(
            f"{root / POSES_BOUNDS_FILE}: rescaling by 1 / (bd_factor * min near) = {scale:.3g} gives non-finite poses "
            "or bounds; expected bounds and camera positions of moderate magnitude"
        )

    # --- what the held-out views are scored against
    if layout == "triplet":
        reference = {"sharp": True, "source": "f11"}
    elif aif_folder is not None:
        reference = {"sharp": True, "source": "aif_folder"}
    elif sharp_every is not None:
        if isinstance(sharp_every, bool) or int(sharp_every) < 2 or int(sharp_every) != int(holdout):
            raise DataError(f"sharp_every={sharp_every!r} with holdout={holdout}: expected an int >= 2 equal to holdout "
                            "(the sharp photos are the held-out views)")
        reference = {"sharp": True, "source": f"every {int(sharp_every)}-th image"}
    else:
        reference = {"sharp": bool(photos_sharp), "source": "photos"}

    # --- which image each view holds
    test_set = set(int(i) for i in test_ids)
    images = torch.empty((n, height, width, 3), dtype=torch.float32)
    kinds: list[str] = []
    for i in range(n):
        if layout == "triplet":
            kind = KIND_ALL_IN_FOCUS if i in test_set else training_kind(i, train_mix)
        else:
            kind = KIND_ALL_IN_FOCUS if (i in test_set and KIND_ALL_IN_FOCUS in per_kind) else llff_kind
        images[i] = per_kind[kind][i]
        kinds.append(kind)
    aif_images = per_kind.get(KIND_ALL_IN_FOCUS)

    extras: dict = {
        "reference": reference,
        "recenter_transform": transform,
        "files": files,
        "bounds": torch.from_numpy(bounds.astype(np.float32)),
        "image_folder": str(image_root),
        "factor": factor,
        "layout": layout,
        "holdout": int(holdout),
        "train_mix": train_mix,
    }

    # --- optional extras
    lens_truth = None
    lens_path = root / LENS_TRUTH_FILE
    if lens_path.is_file():
        table = read_lens_truth(lens_path, n)
        # K is in pixels: the file's values are at the poses_bounds resolution, SceneData's at the
        # loaded one (like focal_px, divided by the factor). Disparities stay in dataset units.
        table = [
            {
                k: LensTruth(None if t.K_px_per_disparity is None else t.K_px_per_disparity / factor, t.focus_disparity, k)
                for k, t in row.items()
            }
            for row in table
        ]
        lens_truth = []
        for i, kind in enumerate(kinds):
            truth = table[i].get(kind)
            if truth is None:
                warnings.warn(f"{lens_path}: no {kind} entry for image {i}; its lens truth is unknown", stacklevel=2)
                truth = LensTruth(None, None, kind)
            lens_truth.append(truth)
        extras["lens_truth_all"] = table
    depth_dir = root / DEPTH_FOLDER
    if depth_dir.is_dir():
        extras["depth"] = read_depth_folder(depth_dir, n, height, width) * scale
    sparse_points = None
    sparse_path = root / SPARSE_POINTS_FILE
    if sparse_path.is_file():
        sparse_points = read_sparse_points(sparse_path, n, scale, transform)

    return SceneData(
        name=name or root.resolve().name,
        images=images,
        poses=torch.from_numpy(c2w.astype(np.float32)),
        focal_px=focal_px,
        height=height,
        width=width,
        near=float(bounds.min()),
        far=float(bounds.max()),
        train_ids=torch.from_numpy(train_ids),
        test_ids=torch.from_numpy(test_ids),
        kinds=kinds,
        ndc=bool(ndc),
        ndc_near=NDC_NEAR_WORKING if bd_factor else float(bounds.min()),
        scale=scale,
        lens_truth=lens_truth,
        aif_images=aif_images,
        sparse_points=sparse_points,
        root=str(root),
        extras=extras,
    )
