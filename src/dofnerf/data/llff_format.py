"""The LLFF ``poses_bounds.npy`` format, encoded and decoded (no rescaling, no recentering).

Each row has 17 float64 numbers: a 3x5 matrix flattened row-major, then near and far bounds.
The 3x5 matrix's first four columns are the camera-to-world rotation and centre with axes
[down, right, backwards]; the fifth column is (H, W, focal_px). In memory dofnerf uses OpenGL axes
[right, up, backwards]: right = file column 1, up = -file column 0, backwards = file column 2.
"""

from __future__ import annotations

import numpy as np

POSES_BOUNDS_COLUMNS = 17


def opengl_to_llff_columns(c2w_opengl: np.ndarray) -> np.ndarray:
    """(N, 3, 4) [right, up, backwards, centre] -> (N, 3, 4) [down, right, backwards, centre]."""
    right, up, back, centre = (c2w_opengl[..., i] for i in range(4))
    return np.stack([-up, right, back, centre], axis=-1)


def llff_to_opengl_columns(c2w_llff: np.ndarray) -> np.ndarray:
    """(N, 3, 4) [down, right, backwards, centre] -> (N, 3, 4) [right, up, backwards, centre]."""
    down, right, back, centre = (c2w_llff[..., i] for i in range(4))
    return np.stack([right, -down, back, centre], axis=-1)


def encode_poses_bounds(
    c2w_opengl: np.ndarray, height: int, width: int, focal_px: float | np.ndarray, bounds: np.ndarray
) -> np.ndarray:
    """Build the (N, 17) array.

    Args:
        c2w_opengl: (N, 3, 4) camera-to-world, OpenGL axes.
        height, width: image size in pixels; focal_px: focal length in pixels, one for all or (N,) per image.
        bounds: (N, 2) near and far scene depth per image (positive, near < far).
    Returns:
        (N, 17) float64.
    """
    c2w_opengl = np.asarray(c2w_opengl, dtype=np.float64)
    n = c2w_opengl.shape[0]
    llff = opengl_to_llff_columns(c2w_opengl)
    focal = np.broadcast_to(np.asarray(focal_px, dtype=np.float64).reshape(-1), (n,))
    hwf = np.stack([np.full(n, float(height)), np.full(n, float(width)), focal], axis=1)[:, :, None]
    mat = np.concatenate([llff, hwf], axis=-1)  # (N, 3, 5)
    return np.concatenate([mat.reshape(n, 15), np.asarray(bounds, dtype=np.float64).reshape(n, 2)], axis=1)


def decode_poses_bounds(array: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split an (N, 17) array.

    Returns:
        c2w_opengl (N, 3, 4), hwf (N, 3) as (H, W, focal_px), bounds (N, 2).
    """
    array = np.asarray(array, dtype=np.float64)
    mat = array[:, :15].reshape(-1, 3, 5)
    return llff_to_opengl_columns(mat[..., :4]), mat[..., 4], array[:, 15:17]
