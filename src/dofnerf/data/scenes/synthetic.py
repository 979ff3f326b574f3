"""The paper's synthetic protocol: shallow-DoF images made from all-in-focus images and depth.

DoF-NeRF's synthetic dataset took LLFF images as the all-in-focus views, DPT disparity, and BokehMe
with blur parameter 20 and focus 0.1 / 0.9 of the normalised disparity (supplement, section 3.2). Here,
per image:

    disp = 1 / z                                   (z: the depth map, inf -> disparity 0)
    disp_norm = (disp - min) / max(max - min, DISPARITY_RANGE_MIN)     (BokehMe: per-image [0, 1])
    defocus = blur_parameter * (disp_norm - focus)  (signed CoC radius, pixels of the written images)
    f4_bak = scatter_defocus(f11, defocus(focus=0.1)),  f4_obj = ... (focus=0.9)

with :func:`dofnerf.ops.scatter.scatter_defocus` at ``gamma`` = :data:`SYNTHETIC_GAMMA` = 4 (BokehMe's
and the released render helpers' value; the released trainer uses 2 for training, which is the
model's choice, not the data's). focus 0.1 is near the far end of the disparity range, so the
background is sharp (``f4_bak``); 0.9 focuses the foreground (``f4_obj``).

The ground truth of these images in the DoF-NeRF parametrisation S = K (disp - focus_disparity) is
exact: ``K = blur_parameter / (max - min)`` pixels per unit disparity and
``focus_disparity = min + focus (max - min)`` (units of the depth maps).

Works on any scene folder with ``depth/*.npy`` (float z along the optical axis, sorted like the images)
and either ``images/f11/`` (triplet layout) or images directly in ``images/`` (plain LLFF): it writes
``images/f4_bak/``, ``images/f4_obj/`` (and ``images/f11/`` copies for a plain LLFF folder) beside.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from dofnerf.data.layout import (
    DEPTH_FOLDER,
    IMAGES_FOLDER,
    KIND_ALL_IN_FOCUS,
    KIND_BACKGROUND,
    KIND_FOREGROUND,
    LENS_TRUTH_FILE,
    POSES_BOUNDS_FILE,
)
from dofnerf.data.scenes.images import write_scene_image
from dofnerf.data.scenes.textures import srgb_to_linear
from dofnerf.errors import ConfigError, DataError
from dofnerf.io import atomic_write_json, list_images, read_image
from dofnerf.ops.scatter import scatter_defocus

SYNTHETIC_GAMMA = 4.0
"""Gamma of the scatter's linearisation for the synthetic protocol (BokehMe's value)."""
BLUR_PARAMETER = 20.0
"""BokehMe blur parameter of the paper's synthetic dataset (pixels at full normalised disparity)."""
FOCUS_BAK = 0.1
FOCUS_OBJ = 0.9
DISPARITY_RANGE_MIN = 1e-8
"""Floor of (max - min) disparity in the per-image normalisation: guards a division by zero on a
constant-depth image (then every normalised disparity is 0)."""


def normalised_disparity(depth: torch.Tensor) -> tuple[torch.Tensor, float, float]:
    """(H, W) depth z (> 0, inf allowed: disparity 0) -> (disp_norm in [0, 1], min disp, max disp)."""
    disp = 1.0 / depth.double()
    lo, hi = float(disp.min()), float(disp.max())
    return ((disp - lo) / max(hi - lo, DISPARITY_RANGE_MIN)), lo, hi


def synthetic_defocus(depth: torch.Tensor, focus: float, blur_parameter: float = BLUR_PARAMETER) -> tuple[torch.Tensor, float, float]:
    """Signed defocus radius (H, W) px, and its exact (K, focus_disparity) in depth-map units."""
    norm, lo, hi = normalised_disparity(depth)
    k = blur_parameter / max(hi - lo, DISPARITY_RANGE_MIN)
    return blur_parameter * (norm - focus), k, lo + focus * (hi - lo)


def _read_depths(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise DataError(f"{folder}: no depth folder; the synthetic protocol needs depth/NNN.npy per image")
    files = sorted(p for p in folder.iterdir() if p.suffix == ".npy" and not p.name.startswith("."))
    if not files:
        raise DataError(f"{folder}: no .npy depth maps found")
    return files


def _load_depth(path: Path, shape: tuple[int, int]) -> torch.Tensor:
    try:
        depth = np.load(path)
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: cannot read depth ({type(exc).__name__}: {exc})") from None
    if depth.ndim != 2:
        raise DataError(f"{path}: depth has shape {depth.shape}; expected (H, W)")
    if np.isnan(depth).any() or (depth <= 0).any():
        raise DataError(f"{path}: depth must be > 0 (inf allowed for empty pixels); found NaN or <= 0")
    t = torch.from_numpy(depth.astype(np.float64))
    if tuple(t.shape) != shape:  # nearest-pixel resampling to the image size
        t = torch.nn.functional.interpolate(t[None, None], size=shape, mode="nearest")[0, 0]
    return t


def synthesize_dof(
    scene_dir: str | os.PathLike,
    *,
    blur_parameter: float = BLUR_PARAMETER,
    focus_bak: float = FOCUS_BAK,
    focus_obj: float = FOCUS_OBJ,
    gamma: float = SYNTHETIC_GAMMA,
    factor: Optional[int] = None,
    overwrite: bool = False,
    write_truth: bool = False,
) -> list[dict]:
    """Write ``images/f4_bak`` and ``images/f4_obj`` made from the all-in-focus images and depth maps.

    Args:
        scene_dir: folder with ``depth/`` and ``images/f11/`` or images in ``images/``.
        blur_parameter, focus_bak, focus_obj, gamma: the protocol (module docstring).
        factor: also write ``images_<factor>/`` (box-averaged in linear radiance; size must divide).
        overwrite: replace existing f4 images (otherwise an existing ``images/f4_*`` is an error).
        write_truth: also write ``lens_truth.json`` with these entries (refuses to replace one
            unless ``overwrite``).
    Returns:
        lens-truth entries (one per written full-resolution image), as in ``lens_truth.json``.
    """
    for key, value in (("blur_parameter", blur_parameter), ("gamma", gamma)):
        if not np.isfinite(value) or value <= 0:
            raise ConfigError(f"{key}={value!r} must be a positive number")
    for key, value in (("focus_bak", focus_bak), ("focus_obj", focus_obj)):
        if not 0.0 <= value <= 1.0:
            raise ConfigError(f"{key}={value!r} must be in [0, 1] (a fraction of the normalised disparity)")
    scene_dir = Path(scene_dir)
    images_dir = scene_dir / IMAGES_FOLDER
    plain = not (images_dir / KIND_ALL_IN_FOCUS).is_dir()
    source_dir = images_dir if plain else images_dir / KIND_ALL_IN_FOCUS
    if not source_dir.is_dir():
        raise DataError(f"{source_dir}: no images folder; expected images/f11/ or images in images/")
    sources = list_images(source_dir)
    depths = _read_depths(scene_dir / DEPTH_FOLDER)
    if len(sources) != len(depths):
        raise DataError(f"{scene_dir}: {len(sources)} images in {source_dir} but {len(depths)} depth maps in depth/")
    if not overwrite:
        for kind in (KIND_BACKGROUND, KIND_FOREGROUND) + ((KIND_ALL_IN_FOCUS,) if plain else ()):
            if (images_dir / kind).exists():
                raise DataError(f"{images_dir / kind}: exists; pass overwrite=true to replace its images")
    focal = None
    poses_path = scene_dir / POSES_BOUNDS_FILE
    if poses_path.is_file():
        focal = float(np.load(poses_path)[0, 14])
    entries = []
    for index, (src, dpath) in enumerate(zip(sources, depths)):
        image = torch.from_numpy(read_image(src)).double()
        depth = _load_depth(dpath, tuple(image.shape[:2]))
        if factor is not None and (image.shape[0] % factor or image.shape[1] % factor):
            raise ConfigError(f"factor={factor}: {src} is {image.shape[1]}x{image.shape[0]}, not divisible")
        if plain:
            write_scene_image(scene_dir, KIND_ALL_IN_FOCUS, index, srgb_to_linear(image), factor, name=src.stem)
        for kind, focus in ((KIND_BACKGROUND, focus_bak), (KIND_FOREGROUND, focus_obj)):
            defocus, k, focus_disp = synthetic_defocus(depth, focus, blur_parameter)
            out = scatter_defocus(image[None].contiguous(), defocus[None].contiguous(), gamma=gamma)[0]
            write_scene_image(scene_dir, kind, index, srgb_to_linear(out.clamp(0, 1)), factor, name=src.stem)
            entries.append({
                "index": index,
                "kind": kind,
                "file": f"{IMAGES_FOLDER}/{kind}/{src.stem}.png",
                "focal_px": focal,
                "aperture_diameter": None if focal is None else 2.0 * k / focal,
                "focus_distance": (1.0 / focus_disp) if focus_disp > 0 else None,
                "K_px_per_disparity": k,
                "focus_disparity": focus_disp,
                "protocol": {"blur_parameter": blur_parameter, "focus": focus, "gamma": gamma},
            })
    if write_truth:
        target = scene_dir / LENS_TRUTH_FILE
        if target.exists() and not overwrite:
            raise DataError(f"{target}: exists; pass overwrite=true to replace it")
        atomic_write_json(target, {"protocol": "synthetic", "images": entries})
    return entries
