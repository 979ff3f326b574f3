"""The test scene: a tiny analytic scene folder for end-to-end tests (no scene generator, no downloads).

Two textured planes facing the cameras (a foreground card in front of a background wall), cameras on
a small grid in the plane z = 0 looking down -z (OpenGL axes, dataset units). Written in the triplet
layout (the three kinds hold the same pinhole image: the scene is for plumbing, not for DoF), with
``poses_bounds.npy`` and exact ``depth/NNN.npy`` (optical-axis depth through pixel centres, the
convention of :mod:`dofnerf.data.sparse`), so ``data.sparse_points=groundtruth`` works on it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dofnerf.data.layout import DEPTH_FOLDER, IMAGES_FOLDER, KINDS, POSES_BOUNDS_FILE
from dofnerf.data.llff import load_scene
from dofnerf.data.llff_format import encode_poses_bounds
from dofnerf.data.scene import SceneData
from dofnerf.io import write_png

CARD_DEPTH = 4.0
"""Depth of the foreground card (dataset units)."""
WALL_DEPTH = 10.0
"""Depth of the background wall."""
CARD_HALF_SIZE = (0.9, 0.7)
"""Half width / height of the card (x, y)."""


def _texture(x: np.ndarray, y: np.ndarray, tint: tuple[float, float, float], freq: float) -> np.ndarray:
    base = 0.5 + 0.35 * np.sin(freq * x)[..., None] * np.cos(freq * 0.8 * y)[..., None]
    return np.clip(base * np.asarray(tint)[None, None, :] + 0.1, 0.0, 1.0)


def render_plane_view(centre_xy: tuple[float, float], height: int, width: int, focal_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) image and (H, W) depth of the two-plane scene from a camera at (x, y, 0) looking down -z."""
    jj, ii = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    dx, dy = (jj - width / 2) / focal_px, -(ii - height / 2) / focal_px
    cx, cy = centre_xy
    card_x, card_y = cx + CARD_DEPTH * dx, cy + CARD_DEPTH * dy
    on_card = (np.abs(card_x) < CARD_HALF_SIZE[0]) & (np.abs(card_y) < CARD_HALF_SIZE[1])
    wall_x, wall_y = cx + WALL_DEPTH * dx, cy + WALL_DEPTH * dy
    image = np.where(
        on_card[..., None], _texture(card_x, card_y, (1.0, 0.55, 0.3), 9.0), _texture(wall_x, wall_y, (0.3, 0.6, 1.0), 3.0)
    )
    depth = np.where(on_card, CARD_DEPTH, WALL_DEPTH)
    return image.astype(np.float32), depth.astype(np.float32)


def write_plane_scene(folder: str | Path, *, num_views: int = 8, height: int = 24, width: int = 32,
                      focal_px: float = 28.0, depth: bool = True) -> Path:
    """Write the scene into ``folder`` (created); returns it."""
    folder = Path(folder)
    side = int(np.ceil(np.sqrt(num_views)))
    offsets = [((k % side) / max(side - 1, 1) - 0.5, (k // side) / max(side - 1, 1) - 0.5) for k in range(num_views)]
    centres = [(0.4 * ox, 0.3 * oy) for ox, oy in offsets]
    c2w = np.zeros((num_views, 3, 4))
    c2w[:, :, :3] = np.eye(3)
    c2w[:, :2, 3] = np.asarray(centres)
    bounds = np.tile([0.9 * CARD_DEPTH, 1.1 * WALL_DEPTH], (num_views, 1))
    folder.mkdir(parents=True, exist_ok=True)
    np.save(folder / POSES_BOUNDS_FILE, encode_poses_bounds(c2w, height, width, focal_px, bounds))
    for k, centre in enumerate(centres):
        image, depth_map = render_plane_view(centre, height, width, focal_px)
        for kind in KINDS:
            write_png(folder / IMAGES_FOLDER / kind / f"{k:03d}.png", image)
        if depth:
            (folder / DEPTH_FOLDER).mkdir(exist_ok=True)
            np.save(folder / DEPTH_FOLDER / f"{k:03d}.npy", depth_map)
    return folder


def load_plane_scene(folder: str | Path, *, num_views: int = 8, height: int = 24, width: int = 32,
                     focal_px: float = 28.0, holdout: int = 4) -> SceneData:
    """Write the scene into ``folder`` (:func:`write_plane_scene`) and load it as training does
    (:func:`dofnerf.data.llff.load_scene`: triplet layout, NDC rays, every ``holdout``-th view a test view)."""
    write_plane_scene(folder, num_views=num_views, height=height, width=width, focal_px=focal_px)
    return load_scene(folder, layout="triplet", factor=1, holdout=holdout, train_mix="f11", ndc=True)
