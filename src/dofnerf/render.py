"""Controllable depth of field from novel viewpoints (``dofnerf-render run_dir=<run>``).

Renders each view once with the backbone (sharp radiance + disparity), then applies the scatter with
any aperture, focus and bokeh shape (round or polygonal): changing the lens costs only the scatter.
Writes, under ``<run_dir>/render`` (or ``out``):

    view_NNN_aif.png        all-in-focus render
    view_NNN_dof.png        with the chosen lens
    view_NNN_disparity.png  disparity (colour-mapped)
    focus_sweep.mp4|gif     focus from near to far over the first view (and its frames as PNGs)
    aperture_sweep.mp4|gif  aperture from 0 to 2x the chosen one
    lens.json               the lens values used, in dataset units
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import imageio.v3 as iio
import numpy as np
import torch
from omegaconf import DictConfig
from tqdm import tqdm

from dofnerf.data.rays import pose_rays
from dofnerf.dof.head import ScatterHead
from dofnerf.dof.units import (
    K_from_dataset,
    K_to_dataset,
    disparity_from_dataset,
    disparity_from_dataset_distance,
    disparity_to_dataset,
)
from dofnerf.errors import ConfigError
from dofnerf.io import atomic_write, atomic_write_json, to_uint8, write_png
from dofnerf.ops.camera_paths import spiral_path
from dofnerf.runs.evaluate import render_image
from dofnerf.runs.load import load_run
from dofnerf.runs.machine import pick_device
from dofnerf.train.callbacks import disparity_to_rgb

#: Smallest scene bound (working units) used for the spiral's look-at depth: guards 1 / near for a
#: scene whose near bound is 0.
SPIRAL_MIN_BOUND = 1e-3
#: Smallest disparity range the default focus-sweep aperture is scaled by: guards a flat view.
SWEEP_MIN_DISPARITY_RANGE = 1e-3


def spiral_focus_depth(near: float, far: float) -> float:
    """Look-at depth of the spiral path: the harmonic mean of the scene bounds (LLFF's choice)."""
    return 2.0 / (1.0 / max(near, SPIRAL_MIN_BOUND) + 1.0 / max(far, SPIRAL_MIN_BOUND))


#: Frames per second of the sweep videos.
VIDEO_FPS = 12


def _write_video(path: Path, frames: list[np.ndarray], fps: int = VIDEO_FPS) -> Path:
    """Write ``frames`` ((H, W, 3) floats in [0, 1]) as a looping GIF or an H.264 MP4, atomically."""
    stack = np.stack([to_uint8(f) for f in frames])
    if path.suffix == ".gif":
        atomic_write(path, lambda p: iio.imwrite(p, stack, extension=".gif", duration=1000 / fps, loop=0))
    else:
        # even sizes for yuv420p
        h, w = stack.shape[1] // 2 * 2, stack.shape[2] // 2 * 2
        atomic_write(path, lambda p: iio.imwrite(p, stack[:, :h, :w], extension=".mp4", fps=fps, codec="libx264"))
    return path


def resolve_lens(cfg: DictConfig, module, scene) -> tuple[float, float]:
    """(K, focus disparity) in WORKING units from the render config (dataset units) or the learned means."""
    scale = float(scene.scale)
    learned_K = learned_focus = None
    if module.lens is not None:
        ids = scene.train_ids
        learned_K = float(module.lens.K(ids).mean())
        learned_focus = float(module.lens.focus_disparity(ids).mean())
    if cfg.aperture_K is not None:
        if float(cfg.aperture_K) < 0:
            raise ConfigError(f"aperture_K={cfg.aperture_K}: expected a non-negative number")
        K = K_from_dataset(float(cfg.aperture_K), scale)
    else:
        K = learned_K if learned_K is not None else 0.0
    if cfg.focus_disparity is not None:
        if float(cfg.focus_disparity) <= 0:
            raise ConfigError(f"focus_disparity={cfg.focus_disparity}: expected a positive number")
        focus = disparity_from_dataset(float(cfg.focus_disparity), scale)
    elif cfg.focus_distance is not None:
        if float(cfg.focus_distance) <= 0:
            raise ConfigError(f"focus_distance={cfg.focus_distance}: expected a positive distance")
        focus = disparity_from_dataset_distance(float(cfg.focus_distance), scale)
    else:
        focus = learned_focus if learned_focus is not None else 0.5
    return K, focus


def render_poses(cfg: DictConfig, scene) -> list[tuple[str, torch.Tensor]]:
    """(name, pose (3, 4)) of every view to render."""
    path = str(cfg.path)
    if path == "test":
        ids = scene.test_ids.tolist()
    elif path == "train":
        ids = scene.train_ids.tolist()
    elif path == "spiral":
        if int(cfg.frames) <= 0:
            raise ConfigError(f"frames={cfg.frames}: expected a positive integer")
        focus_depth = spiral_focus_depth(scene.near, scene.far)
        poses = spiral_path(scene.poses[scene.train_ids].double(), focus_depth, int(cfg.frames)).float()
        chosen = range(len(poses)) if cfg.views is None else [int(v) for v in cfg.views]
        return [(f"spiral_{i:03d}", poses[i]) for i in chosen if 0 <= i < len(poses)]
    else:
        raise ConfigError(f"path={path!r}: expected test, train or spiral")
    if cfg.views is not None:
        wanted = [int(v) for v in cfg.views]
        bad = [v for v in wanted if v not in ids]
        if bad:
            raise ConfigError(f"views={bad}: not in the {path} views {ids}")
        ids = wanted
    return [(f"view_{i:03d}", scene.poses[i]) for i in ids]


def render_run(cfg: DictConfig) -> Path:
    """Render the views of ``cfg`` (the ``dofnerf-render`` config) and the sweeps; returns the output folder."""
    device = pick_device(str(cfg.device))
    if cfg.blades is not None and int(cfg.blades) < 3:
        raise ConfigError(f"blades={cfg.blades}: expected an integer >= 3 (or null for a round aperture)")
    if float(cfg.gamma) <= 0:
        raise ConfigError(f"gamma={cfg.gamma}: expected a positive number")
    if str(cfg.video_format) not in ("mp4", "gif"):
        raise ConfigError(f"video_format={cfg.video_format!r}: expected mp4 or gif")
    run_cfg, scene, module = load_run(str(cfg.run_dir), cfg.checkpoint, device=device)
    out_dir = Path(cfg.out) if cfg.out else Path(cfg.run_dir) / "render"
    units = module.cfg.method.units if module.use_dof else "physical"
    head = ScatterHead(
        gamma=float(cfg.gamma), units=units, in_focus_radius_px=0.0, ndc_near=scene.ndc_near,
        blades=None if cfg.blades is None else int(cfg.blades), rotation=math.radians(float(cfg.rotation_deg)),
    )
    K, focus = resolve_lens(cfg, module, scene)
    chunk = int(run_cfg.eval.chunk_rays)
    views = render_poses(cfg, scene)
    if not views:
        raise ConfigError("views: nothing to render")
    first: Optional[dict] = None
    for name, pose in tqdm(views, desc="render", unit="view"):
        rays = pose_rays(pose, scene.height, scene.width, scene.focal_px, scene).to(device)
        image = render_image(module.backbone, rays, scene.height, scene.width, chunk=chunk)
        blurred = _apply_lens(head, image, K, focus)
        write_png(out_dir / f"{name}_aif.png", image["rgb"].numpy())
        write_png(out_dir / f"{name}_dof.png", blurred)
        write_png(out_dir / f"{name}_disparity.png", disparity_to_rgb(image["disparity"]))
        first = first or image
    lens_used = {"K": K_to_dataset(K, scene.scale), "focus_disparity": disparity_to_dataset(focus, scene.scale),
                 "blades": cfg.blades,
                 "rotation_deg": float(cfg.rotation_deg), "gamma": float(cfg.gamma), "units": "dataset"}
    sweeps = list(cfg.sweeps or [])
    frames = max(2, int(cfg.frames))
    if "focus" in sweeps and first is not None:
        d = first["disparity"].flatten()
        lo, hi = float(torch.quantile(d, 0.02)), float(torch.quantile(d, 0.98))
        K_sweep = K if K > 0 else 0.25 * min(scene.height, scene.width) / 8 / max(hi - lo, SWEEP_MIN_DISPARITY_RANGE)
        values = np.linspace(hi, lo, frames)
        video = [_apply_lens(head, first, K_sweep, float(v)) for v in values]
        _write_video(out_dir / f"focus_sweep.{cfg.video_format}", video)
        lens_used["focus_sweep"] = {"K": K_to_dataset(K_sweep, scene.scale),
                                    "focus_disparity": [disparity_to_dataset(float(v), scene.scale) for v in values]}
    if "aperture" in sweeps and first is not None:
        K_top = 2 * K if K > 0 else 1.0
        values = np.linspace(0.0, K_top, frames)
        video = [_apply_lens(head, first, float(v), focus) for v in values]
        _write_video(out_dir / f"aperture_sweep.{cfg.video_format}", video)
        lens_used["aperture_sweep"] = {"K": [K_to_dataset(float(v), scene.scale) for v in values],
                                       "focus_disparity": disparity_to_dataset(focus, scene.scale)}
    atomic_write_json(out_dir / "lens.json", lens_used)
    return out_dir


def _apply_lens(head, image: dict, K: float, focus: float) -> np.ndarray:
    if K <= 0:
        return image["rgb"].numpy()
    rgb = image["rgb"][None]
    disparity = image["disparity"][None]
    with torch.no_grad():
        blurred, _, _ = head({"rgb": rgb}, disparity, torch.tensor([K]), torch.tensor([focus]))
    return blurred["rgb"][0].clamp(0, 1).numpy()
