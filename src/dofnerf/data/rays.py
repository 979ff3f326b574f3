"""Pinhole camera rays and the NDC warp, as pure functions (tensors in, tensors out).

Camera convention: pixel (x, y) (column, row; integer indices) is the square [x, x + 1) x [y, y + 1)
of the image plane and its ray goes through its centre, so it looks along the camera-space direction
``((x + 0.5 - W/2) / f, -(y + 0.5 - H/2) / f, -1)`` in OpenGL axes [right, up, backwards] (principal
point at (W / 2, H / 2) in continuous coordinates). This is COLMAP's and the built-in scene
generator's convention; NeRF's ``get_rays`` omits the 0.5 (a half-pixel principal-point shift).
World directions are the camera-to-world rotation applied to it, origins the camera centre.

NDC (NeRF's ``ndc_rays``, for forward-facing scenes in the recentred working frame): origins are first
shifted along the ray to the plane z = -n (n = ``ndc_near``), then

    o' = (-f/(W/2) * o_x/o_z, -f/(H/2) * o_y/o_z, 1 + 2n/o_z)
    d' = (-f/(W/2) * (d_x/d_z - o_x/o_z), -f/(H/2) * (d_y/d_z - o_y/o_z), -2n/o_z)

so that t in [0, 1) on the NDC ray covers world depth z in [-n, -inf) and the metric disparity is
``-1/z = (1 - t) / n`` (linear in t). :func:`ndc_to_world` inverts the warp for points.
"""

from __future__ import annotations

import torch
from torch import Tensor

from dofnerf.api import Rays

NDC_MIN_ABS_DIR_Z = 1e-9
"""Smallest |d_z| of a world ray accepted by the NDC warp: guards the division by d_z (a ray parallel
to the image plane never reaches the near plane; forward-facing cameras never produce one)."""

PIXEL_CENTER = 0.5
"""Offset from a pixel's integer index to its centre in continuous image coordinates."""

VIEWDIR_MIN_NORM = 1e-12
"""Floor on the direction norm when normalising view directions (guards a zero direction)."""


def camera_directions(pixels_xy: Tensor, height: int, width: int, focal_px: float) -> Tensor:
    """Camera-space ray directions.

    Args:
        pixels_xy: (N, 2) pixel coordinates (x = column, y = row) in index units (the centre of
            pixel (i, j) is (i, j)), float or int.
    Returns:
        (N, 3) directions (x, y, -1) scaled so that the z component is -1 (not unit).
    """
    xy = pixels_xy.to(torch.get_default_dtype() if not pixels_xy.is_floating_point() else pixels_xy.dtype)
    x = (xy[:, 0] + PIXEL_CENTER - width * 0.5) / focal_px
    y = -(xy[:, 1] + PIXEL_CENTER - height * 0.5) / focal_px
    return torch.stack([x, y, -torch.ones_like(x)], dim=-1)


def world_rays(c2w: Tensor, cam_dirs: Tensor) -> tuple[Tensor, Tensor]:
    """Camera rays in world space.

    Args:
        c2w: (N, 3, 4) or (3, 4) camera-to-world (OpenGL axes).
        cam_dirs: (N, 3) camera-space directions.
    Returns:
        origins (N, 3) (the camera centres), directions (N, 3) = R @ cam_dir (not unit).
    """
    if c2w.dim() == 2:
        c2w = c2w.expand(cam_dirs.shape[0], 3, 4)
    c2w = c2w.to(cam_dirs.dtype)
    directions = torch.einsum("nij,nj->ni", c2w[:, :, :3], cam_dirs)
    return c2w[:, :, 3].clone(), directions


def ndc_rays(origins: Tensor, directions: Tensor, height: int, width: int, focal_px: float, near: float) -> tuple[Tensor, Tensor]:
    """NeRF's NDC warp of world rays (see module docstring).

    Args:
        origins, directions: (N, 3) world rays (directions with d_z < 0 for forward-facing cameras).
        near: the NDC near plane n > 0 (working units).
    Returns:
        origins_ndc (N, 3) and directions_ndc (N, 3); t in [0, 1] spans z_world from -n to -inf.
    """
    dz = directions[:, 2]
    dz = torch.where(dz.abs() < NDC_MIN_ABS_DIR_Z, torch.full_like(dz, -NDC_MIN_ABS_DIR_Z), dz)
    t_shift = -(near + origins[:, 2]) / dz
    o = origins[:, :2] + t_shift[:, None] * directions[:, :2]
    ox, oy = o.unbind(-1)
    oz = torch.full_like(dz, -near)  # the shifted origin lies on the near plane by construction
    dx, dy = directions[:, 0], directions[:, 1]
    ax = -focal_px / (width * 0.5)
    ay = -focal_px / (height * 0.5)
    o_ndc = torch.stack([ax * ox / oz, ay * oy / oz, 1.0 + 2.0 * near / oz], dim=-1)
    d_ndc = torch.stack([ax * (dx / dz - ox / oz), ay * (dy / dz - oy / oz), -2.0 * near / oz], dim=-1)
    return o_ndc, d_ndc


def ndc_to_world(points_ndc: Tensor, height: int, width: int, focal_px: float, near: float) -> Tensor:
    """Inverse of the NDC projection for points.

    Args:
        points_ndc: (N, 3) points in NDC with z' < 1.
    Returns:
        (N, 3) world points: z = 2n / (z' - 1), x = -x' z W / (2 f), y = -y' z H / (2 f).
    """
    xn, yn, zn = points_ndc.unbind(-1)
    z = 2.0 * near / (zn - 1.0)
    x = -xn * z * (width * 0.5) / focal_px
    y = -yn * z * (height * 0.5) / focal_px
    return torch.stack([x, y, z], dim=-1)


def world_z_to_ndc_t(z_world: Tensor, near: float) -> Tensor:
    """Ray parameter t of an NDC ray at world depth z (< 0): t = 1 + n / z (so disparity = (1 - t) / n)."""
    return 1.0 + near / z_world


def unit(v: Tensor) -> Tensor:
    """(N, 3) -> (N, 3) unit vectors (norm floored at VIEWDIR_MIN_NORM)."""
    return v / v.norm(dim=-1, keepdim=True).clamp_min(VIEWDIR_MIN_NORM)


def make_rays(
    c2w: Tensor,
    pixels_xy: Tensor,
    image_index: Tensor,
    *,
    height: int,
    width: int,
    focal_px: float,
    ndc: bool,
    ndc_near: float,
    near: float,
    far: float,
) -> Rays:
    """Rays through given pixels.

    Args:
        c2w: (N, 3, 4) per-ray or (3, 4) shared camera-to-world.
        pixels_xy: (N, 2) pixel coordinates (x, y); image_index: (N,) int64.
        near, far: metric ray interval (used when not ``ndc``; NDC rays get [0, 1]).
    Returns:
        Rays (float32 unless the inputs are float64).
    """
    dtype = c2w.dtype if c2w.is_floating_point() else torch.float32
    cam = camera_directions(pixels_xy.to(dtype), height, width, focal_px)
    origins, directions = world_rays(c2w.to(dtype), cam)
    viewdirs = unit(directions)
    n = origins.shape[0]
    if ndc:
        origins, directions = ndc_rays(origins, directions, height, width, focal_px, ndc_near)
        near_t, far_t = torch.zeros(n, dtype=dtype), torch.ones(n, dtype=dtype)
    else:
        near_t, far_t = torch.full((n,), float(near), dtype=dtype), torch.full((n,), float(far), dtype=dtype)
    return Rays(
        origins=origins,
        directions=directions,
        viewdirs=viewdirs,
        near=near_t,
        far=far_t,
        image_index=image_index.to(torch.int64),
        ndc=bool(ndc),
        ndc_near=float(ndc_near),
    )


def grid_pixels(height: int, width: int) -> Tensor:
    """(H * W, 2) int64 pixel coordinates (x, y), row-major (y outer)."""
    ys, xs = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    return torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=-1)


def scene_rays(scene, image_ids: Tensor, pixels_xy: Tensor) -> Rays:
    """Rays of a SceneData for (N,) image indices and (N, 2) pixels (x, y)."""
    return make_rays(
        scene.poses[image_ids],
        pixels_xy,
        image_ids,
        height=scene.height,
        width=scene.width,
        focal_px=scene.focal_px,
        ndc=scene.ndc,
        ndc_near=scene.ndc_near,
        near=scene.near,
        far=scene.far,
    )


def image_rays(scene, image_index: int) -> Rays:
    """All H * W rays of one view of ``scene`` (row-major: pixel (x, y) is ray y * W + x)."""
    pixels = grid_pixels(scene.height, scene.width)
    ids = torch.full((pixels.shape[0],), int(image_index), dtype=torch.int64)
    return scene_rays(scene, ids, pixels)


def pose_rays(pose: Tensor, height: int, width: int, focal_px: float, scene, *, image_index: int = -1) -> Rays:
    """All rays of a novel camera ``pose`` (3, 4) (working units, OpenGL axes), row-major.

    Uses the scene's NDC setting, ``ndc_near`` and metric bounds. ``image_index`` (default -1: no
    training image) is what per-image lookups (lens parameters) see.
    """
    pixels = grid_pixels(height, width)
    ids = torch.full((pixels.shape[0],), int(image_index), dtype=torch.int64)
    return make_rays(
        torch.as_tensor(pose, dtype=torch.float32)[:3, :4],
        pixels,
        ids,
        height=height,
        width=width,
        focal_px=focal_px,
        ndc=scene.ndc,
        ndc_near=scene.ndc_near,
        near=scene.near,
        far=scene.far,
    )
