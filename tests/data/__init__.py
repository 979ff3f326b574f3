"""Tiny on-disk scene fixtures for the data-layer tests (written here, independent of the generator)."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from dofnerf.data.llff_format import encode_poses_bounds
from dofnerf.io import write_png

FIXTURE_H, FIXTURE_W, FIXTURE_FOCAL = 24, 32, 30.0


def _rotation(yaw: float, pitch: float) -> np.ndarray:
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    return ry @ rx


def fixture_poses(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3, 4) forward-facing OpenGL camera-to-world poses in dataset units (off-origin, tilted)."""
    rng = np.random.default_rng(seed)
    poses = []
    for i in range(n):
        rot = _rotation(0.3 + rng.uniform(-0.05, 0.05), 0.1 + rng.uniform(-0.05, 0.05))
        centre = np.array([5.0 + 0.4 * i, -2.0 + 0.2 * rng.standard_normal(), 3.0 + 0.1 * rng.standard_normal()])
        poses.append(np.concatenate([rot, centre[:, None]], axis=1))
    return np.stack(poses)


def fixture_bounds(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed + 1)
    near = rng.uniform(2.0, 3.0, n)
    return np.stack([near, near + rng.uniform(5.0, 8.0, n)], axis=1)


def fixture_image(i: int, kind: str, h: int = FIXTURE_H, w: int = FIXTURE_W) -> np.ndarray:
    """Deterministic random-ish uint8 (h, w, 3) image for pose i and capture kind."""
    rng = np.random.default_rng(1000 * i + {"f11": 0, "f4_obj": 1, "f4_bak": 2, "": 3}[kind])
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def write_scene(
    root: Path,
    n: int = 6,
    *,
    layout: str = "triplet",
    h: int = FIXTURE_H,
    w: int = FIXTURE_W,
    focal: float = FIXTURE_FOCAL,
    lens_truth: bool = False,
    depth: bool = False,
    sparse: bool = False,
    seed: int = 0,
) -> dict:
    """Write a small scene folder; returns the ground truth that was written (dataset units)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    poses, bounds = fixture_poses(n, seed), fixture_bounds(n, seed)
    np.save(root / "poses_bounds.npy", encode_poses_bounds(poses, h, w, focal, bounds))
    kinds = ("f11", "f4_obj", "f4_bak") if layout == "triplet" else ("",)
    for kind in kinds:
        folder = root / "images" / kind if kind else root / "images"
        folder.mkdir(parents=True, exist_ok=True)
        for i in range(n):
            write_png(folder / f"{i:03d}.png", fixture_image(i, kind, h, w))
    truth: dict = {"poses": poses, "bounds": bounds, "h": h, "w": w, "focal": focal}
    if lens_truth:
        entries = []
        for i in range(n):
            for j, kind in enumerate(("f11", "f4_obj", "f4_bak")):
                entries.append(
                    {
                        "index": i,
                        "kind": kind,
                        "focal_px": focal,
                        "aperture_diameter": 0.0 if kind == "f11" else 0.1 * (j + 1),
                        "focus_distance": 2.5 + j + 0.1 * i,
                    }
                )
        (root / "lens_truth.json").write_text(json.dumps({"images": entries}))
        truth["lens"] = entries
    if depth:
        (root / "depth").mkdir(exist_ok=True)
        maps = np.random.default_rng(seed + 2).uniform(2.0, 9.0, (n, h, w)).astype(np.float32)
        for i in range(n):
            np.save(root / "depth" / f"{i:03d}.npy", maps[i])
        truth["depth"] = maps
    if sparse:
        rng = np.random.default_rng(seed + 3)
        # points in front of camera 0: camera-space (x, y, -z) then to world
        m = 40
        z = rng.uniform(3.0, 8.0, m)
        cam = np.stack([rng.uniform(-0.3, 0.3, m) * z, rng.uniform(-0.2, 0.2, m) * z, -z], axis=1)
        xyz = cam @ poses[0, :, :3].T + poses[0, :, 3]
        vis_point = np.concatenate([np.arange(m)] * n)
        vis_image = np.repeat(np.arange(n), m)
        error = rng.uniform(0.1, 2.0, m)
        np.savez(root / "sparse_points.npz", xyz=xyz, error=error, vis_point=vis_point, vis_image=vis_image)
        truth["xyz"], truth["error"] = xyz, error
    return truth


def tree_hash(root: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under root, plus directory entries (detects additions)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        rel = os.path.relpath(dirpath, root)
        out[rel + "/"] = "dir"
        for name in filenames:
            path = Path(dirpath) / name
            out[os.path.join(rel, name)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out
