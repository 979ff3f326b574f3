"""Controllable depth of field from novel viewpoints (``dofnerf-render run_dir=<run>``).

Renders each view once with the backbone (sharp radiance + disparity), then applies the scatter with
any aperture, focus and bokeh shape (round or polygonal): changing the lens costs only the scatter.
Writes, under ``<run_dir>/render`` (or ``out``):

    view_NNN_aif.png        all-in-focus render
    view_NNN_dof.png        with the chosen lens
    view_NNN_disparity.png  disparity (colour-mapped)
    view_NNN_depth.npy|png  raw depth (``depth=npy``: float32, dataset units, inf where nothing was hit;
                            ``depth=png16``: 16-bit, depth = value * depth_scale.json's scale, 0 = none)
    path_aif.mp4, path_dof.mp4   ``path=spiral|camera_path``: the frames as videos
    camera_path.json        ``path=spiral``: the poses rendered (edit it and render with path=camera_path)
    points.ply              ``point_cloud=true``: coloured points from the rendered depths (dataset frame)
    focus_sweep.mp4|gif     focus from near to far over the first view
    aperture_sweep.mp4|gif  aperture from 0 to 2x the chosen one
    lens.json               the lens values used, in dataset units

The lens: ``aperture_K`` / ``focus_distance`` / ``focus_disparity`` / ``blades`` given, or
``lens_of=<image>`` (that training image's learned lens), or by default the mean learned lens;
``focus_at=x,y`` focuses each view on its pixel (x, y) (the rendered depth there). Camera paths are
JSON ``{"poses": [...]}`` of 3 x 4 (or 4 x 4) camera-to-world matrices in the frame of
``poses_bounds.npy`` (OpenGL axes: x right, y up, z backwards; dataset units).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import imageio.v3 as iio
import numpy as np
import torch
from omegaconf import DictConfig
from torch import Tensor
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
from dofnerf.io import atomic_write, atomic_write_json, read_user_json, to_uint8, write_ply, write_png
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
    """(K, focus disparity) in WORKING units from the render config (dataset units), a chosen training
    image's learned lens (``lens_of``) or the learned means."""
    scale = float(scene.scale)
    learned_K = learned_focus = None
    lens_of = cfg.get("lens_of")
    if lens_of is not None:
        if module.lens is None:
            raise ConfigError(f"lens_of={lens_of}: this run has no learned lens (method={module.cfg['method']['name']})")
        train = scene.train_ids.tolist()
        if isinstance(lens_of, bool) or not isinstance(lens_of, int) or lens_of not in train:
            raise ConfigError(f"lens_of={lens_of!r}: expected a training image index, one of {train}")
    if module.lens is not None:
        ids = scene.train_ids if lens_of is None else torch.tensor([int(lens_of)])
        learned_K = float(module.lens.K(ids).detach().mean())
        learned_focus = float(module.lens.focus_disparity(ids).detach().mean())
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
    elif path in ("spiral", "camera_path"):
        if path == "spiral":
            if int(cfg.frames) <= 0:
                raise ConfigError(f"frames={cfg.frames}: expected a positive integer")
            focus_depth = spiral_focus_depth(scene.near, scene.far)
            poses = spiral_path(scene.poses[scene.train_ids].double(), focus_depth, int(cfg.frames)).float()
        else:
            if not cfg.get("camera_path"):
                raise ConfigError("path=camera_path needs camera_path=<file.json> ({\"poses\": [3x4 or 4x4 matrices]})")
            poses = torch.from_numpy(poses_to_working(read_camera_path(Path(str(cfg.camera_path))), scene)).float()
        chosen = range(len(poses)) if cfg.views is None else [int(v) for v in cfg.views]
        return [(f"{path}_{i:03d}", poses[i]) for i in chosen if 0 <= i < len(poses)]
    else:
        raise ConfigError(f"path={path!r}: expected test, train, spiral or camera_path")
    if cfg.views is not None:
        wanted = [int(v) for v in cfg.views]
        bad = [v for v in wanted if v not in ids]
        if bad:
            raise ConfigError(f"views={bad}: not in the {path} views {ids}")
        ids = wanted
    return [(f"view_{i:03d}", scene.poses[i]) for i in ids]


#: Smallest disparity (working units) taken as a surface for depth and points: guards 1 / d of
#: rays that hit nothing (disparity 0 is infinitely far).
DEPTH_MIN_DISPARITY = 1e-6
#: Smallest accumulated opacity of a pixel that goes into the point cloud (empty space is skipped).
POINT_MIN_ACC = 0.5
#: Largest value of a 16-bit depth PNG; 0 means no depth.
PNG16_MAX = 65535
DEPTH_FORMATS = ("none", "npy", "png16")


def read_camera_path(path: Path) -> np.ndarray:
    """(N, 3, 4) camera-to-world poses from a camera-path JSON (``{"poses": [...]}`` or a bare list)."""
    data = read_user_json(path, "a camera path ({\"poses\": [...]})", ConfigError, key="camera_path")
    poses = data.get("poses") if isinstance(data, dict) else data
    try:
        array = np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError):
        array = np.zeros(0)
    if array.ndim != 3 or array.shape[0] < 1 or array.shape[1:] not in ((3, 4), (4, 4)) or not np.isfinite(array).all():
        raise ConfigError(f"camera_path={path}: expected {{\"poses\": [...]}} with one or more 3 x 4 or 4 x 4 "
                          "finite camera-to-world matrices")
    return array[:, :3, :4]


def poses_to_working(c2w: np.ndarray, scene) -> np.ndarray:
    """(N, 3, 4) camera-to-world in poses_bounds.npy's frame (dataset units) -> working units."""
    from dofnerf.data.llff import apply_transform

    c2w = np.array(c2w, dtype=np.float64)
    c2w[:, :, 3] *= float(scene.scale)
    return apply_transform(np.asarray((scene.extras or {}).get("recenter_transform", np.eye(4))), c2w)


def poses_to_dataset(c2w: np.ndarray, scene) -> np.ndarray:
    """Inverse of :func:`poses_to_working`."""
    from dofnerf.data.llff import apply_transform

    inverse = np.linalg.inv(np.asarray((scene.extras or {}).get("recenter_transform", np.eye(4))))
    out = apply_transform(inverse, np.asarray(c2w, dtype=np.float64))
    out[:, :, 3] /= float(scene.scale)
    return out


def depth_from_disparity(disparity: Tensor, scale: float) -> np.ndarray:
    """(H, W) working-unit disparity -> (H, W) float32 depth along the camera axis in dataset units
    (inf where the disparity is below DEPTH_MIN_DISPARITY)."""
    d = disparity.double().numpy()
    with np.errstate(divide="ignore"):
        depth = np.where(d > DEPTH_MIN_DISPARITY, 1.0 / (np.maximum(d, DEPTH_MIN_DISPARITY) * scale), np.inf)
    return depth.astype(np.float32)


def depth_to_png16(depth: np.ndarray) -> tuple[np.ndarray, float]:
    """(H, W) depth -> (uint16 image, scale) with depth = value * scale; 0 where the depth is not finite."""
    finite = np.isfinite(depth) & (depth > 0)
    top = float(depth[finite].max()) if finite.any() else 1.0
    scale = top / PNG16_MAX
    values = np.zeros(depth.shape, dtype=np.uint16)
    values[finite] = np.clip(np.round(depth[finite] / scale), 1, PNG16_MAX).astype(np.uint16)
    return values, scale


def view_points(image: dict, pose_working: Tensor, focal_px: float, scene, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Coloured points ((M, 3) dataset frame, (M, 3) rgb) of every ``stride``-th pixel of a rendered view
    whose opacity is at least POINT_MIN_ACC."""
    disparity = image["disparity"][::stride, ::stride].double()
    height, width = image["disparity"].shape
    ys, xs = torch.meshgrid(torch.arange(0, height, stride), torch.arange(0, width, stride), indexing="ij")
    keep = (disparity > DEPTH_MIN_DISPARITY) & (image["acc"][::stride, ::stride] >= POINT_MIN_ACC)
    z = 1.0 / disparity[keep].clamp_min(DEPTH_MIN_DISPARITY)
    cam = torch.stack([(xs[keep] + 0.5 - width / 2) / focal_px * z, -(ys[keep] + 0.5 - height / 2) / focal_px * z, -z], -1)
    pose = pose_working.double()
    world = cam @ pose[:, :3].T + pose[:, 3]
    inverse = np.linalg.inv(np.asarray((scene.extras or {}).get("recenter_transform", np.eye(4))))
    dataset = (world.numpy() @ inverse[:3, :3].T + inverse[:3, 3]) / float(scene.scale)
    return dataset, image["rgb"][::stride, ::stride][keep].numpy()


def parse_pixel(value, width: int, height: int) -> tuple[int, int]:
    """``focus_at``: "x,y" (or a list) -> integer pixel inside the image."""
    parts = str(value).split(",") if isinstance(value, str) else list(value)
    try:
        x, y = (int(round(float(v))) for v in parts)
    except (TypeError, ValueError):
        raise ConfigError(f"focus_at={value!r}: expected x,y pixel coordinates") from None
    if not (0 <= x < width and 0 <= y < height):
        raise ConfigError(f"focus_at={x},{y}: outside the {width}x{height} render")
    return x, y


def render_run(cfg: DictConfig) -> Path:
    """Render the views of ``cfg`` (the ``dofnerf-render`` config) and the sweeps; returns the output folder."""
    device = pick_device(str(cfg.device))
    if cfg.blades is not None and int(cfg.blades) < 3:
        raise ConfigError(f"blades={cfg.blades}: expected an integer >= 3 (or null for a round aperture)")
    if float(cfg.gamma) <= 0:
        raise ConfigError(f"gamma={cfg.gamma}: expected a positive number")
    if str(cfg.video_format) not in ("mp4", "gif"):
        raise ConfigError(f"video_format={cfg.video_format!r}: expected mp4 or gif")
    depth_format = str(cfg.get("depth", "none"))
    if depth_format not in DEPTH_FORMATS:
        raise ConfigError(f"depth={depth_format!r}: expected one of {DEPTH_FORMATS}")
    stride = int(cfg.get("point_stride", 4))
    if stride < 1:
        raise ConfigError(f"point_stride={stride}: expected a positive integer")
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
    focus_pixel = None if cfg.get("focus_at") is None else parse_pixel(cfg.focus_at, scene.width, scene.height)
    first: Optional[dict] = None
    frames_aif, frames_dof, points, colours, focus_used, depth_scales = [], [], [], [], {}, {}
    for name, pose in tqdm(views, desc="render", unit="view"):
        rays = pose_rays(pose, scene.height, scene.width, scene.focal_px, scene).to(device)
        image = render_image(module.backbone, rays, scene.height, scene.width, chunk=chunk)
        view_focus = focus
        if focus_pixel is not None:
            view_focus = max(float(image["disparity"][focus_pixel[1], focus_pixel[0]]), DEPTH_MIN_DISPARITY)
            focus_used[name] = disparity_to_dataset(view_focus, scene.scale)
        blurred = _apply_lens(head, image, K, view_focus)
        write_png(out_dir / f"{name}_aif.png", image["rgb"].numpy())
        write_png(out_dir / f"{name}_dof.png", blurred)
        write_png(out_dir / f"{name}_disparity.png", disparity_to_rgb(image["disparity"]))
        if depth_format != "none":
            depth = depth_from_disparity(image["disparity"], float(scene.scale))
            if depth_format == "npy":
                atomic_write(out_dir / f"{name}_depth.npy", lambda p, d=depth: _save_npy(p, d))
            else:
                values, depth_scales[name] = depth_to_png16(depth)
                atomic_write(out_dir / f"{name}_depth.png", lambda p, v=values: iio.imwrite(p, v, extension=".png"))
        if cfg.get("point_cloud"):
            xyz, rgb = view_points(image, pose, scene.focal_px, scene, stride)
            points.append(xyz)
            colours.append(rgb)
        if str(cfg.path) in ("spiral", "camera_path") and cfg.get("video", True):
            frames_aif.append(image["rgb"].numpy())
            frames_dof.append(blurred)
        first = first or image
    if frames_aif and len(frames_aif) > 1:
        _write_video(out_dir / f"path_aif.{cfg.video_format}", frames_aif)
        _write_video(out_dir / f"path_dof.{cfg.video_format}", frames_dof)
    if str(cfg.path) == "spiral":
        dataset_poses = poses_to_dataset(torch.stack([p for _, p in views]).double().numpy(), scene)
        atomic_write_json(out_dir / "camera_path.json", {
            "frame": "poses_bounds.npy (OpenGL camera-to-world, dataset units)",
            "poses": dataset_poses.tolist()})
    if depth_scales:
        atomic_write_json(out_dir / "depth_scale.json", {
            "meaning": "depth along the camera axis (dataset units) = png value * scale; 0 = no depth",
            "scale": depth_scales})
    if cfg.get("point_cloud"):
        xyz, rgb = np.concatenate(points), np.concatenate(colours)
        write_ply(out_dir / "points.ply", xyz, rgb)
    lens_used = {"K": K_to_dataset(K, scene.scale), "focus_disparity": disparity_to_dataset(focus, scene.scale),
                 "blades": cfg.blades, "lens_of": cfg.get("lens_of"),
                 "rotation_deg": float(cfg.rotation_deg), "gamma": float(cfg.gamma), "units": "dataset"}
    if focus_used:
        lens_used["focus_at"] = list(focus_pixel)
        lens_used["focus_disparity_per_view"] = focus_used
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


def _save_npy(path: Path, array: np.ndarray) -> None:
    with open(path, "wb") as handle:
        np.save(handle, array)


def _apply_lens(head, image: dict, K: float, focus: float) -> np.ndarray:
    if K <= 0:
        return image["rgb"].numpy()
    rgb = image["rgb"][None]
    disparity = image["disparity"][None]
    with torch.no_grad():
        blurred, _, _ = head({"rgb": rgb}, disparity, torch.tensor([K]), torch.tensor([focus]))
    return blurred["rgb"][0].clamp(0, 1).numpy()
