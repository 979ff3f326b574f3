"""Monte-Carlo thin-lens and anti-aliased pinhole rendering of a :class:`CompiledScene`.

Camera model (OpenGL camera-to-world ``c2w`` (3, 4), columns [right, up, backwards, centre]): pinhole
intrinsics with focal length ``focal_px`` and the principal point at the image centre; pixel (row i,
column j) covers x in [j, j + 1), y in [i, i + 1) with y pointing down. The camera-frame direction of
image point (x, y) is ((x - W/2) / f, -(y - H/2) / f, -1).

Thin lens (aperture diameter D, focus distance F along the optical axis): the image point (x, y) is
the image of the focus-plane point P = F * direction; a lens sample l on the disk of radius D/2 (in
the camera's x-y plane) gives the ray l -> P. A point at depth z is then spread into a disc of radius
``K * |1/z - 1/F|`` pixels with ``K = focal_px * D / 2`` around its pinhole projection.

Every pixel averages ``samples`` rays in *linear* radiance; the rays use stratified pixel positions
(a box pixel filter, i.e. anti-aliasing) and stratified lens positions (a jittered grid mapped to the
disk by the concentric map), with the two strata paired by a random permutation per pixel. The
pinhole render is the same with D = 0.

Determinism: random numbers come from a generator seeded per (seed, chunk); pixel sums are taken in
float64 over a fixed sample order, so the result does not depend on the number of torch threads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from dofnerf.data.scenes.geometry import CompiledScene

RAYS_PER_CHUNK = 1 << 16
"""Rays traced per vectorised batch (bounds peak memory at a few tens of MB)."""
CULL_MARGIN_PX = 2.0
"""Extra pixels around each primitive's conservative screen box (covers the pixel footprint of the
jittered samples and rounding): a primitive is only tested for chunks of rows its box overlaps."""


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: ``c2w`` (3, 4) OpenGL camera-to-world as nested tuples, size in pixels."""

    c2w: tuple
    focal_px: float
    width: int
    height: int

    def c2w_array(self) -> np.ndarray:
        return np.asarray(self.c2w, dtype=np.float64)


@dataclass(frozen=True)
class ThinLens:
    """Aperture diameter D (scene units) and focus distance F (scene units, along the optical axis)."""

    aperture_diameter: float
    focus_distance: float

    def coc_slope_px(self, focal_px: float) -> float:
        """K = focal_px * D / 2: signed CoC radius in pixels per unit of inverse depth."""
        return focal_px * self.aperture_diameter / 2.0


def stratified_unit_square(num_pixels: int, samples: int, generator: torch.Generator) -> Tensor:
    """Stratified points in [0, 1)^2, a fresh jitter per pixel.

    A jittered n x n grid when ``samples`` = n^2, otherwise a Latin hypercube (stratified per axis).

    Returns:
        (num_pixels, samples, 2) float64.
    """
    n = math.isqrt(samples)
    jitter = torch.rand((num_pixels, samples, 2), generator=generator, dtype=torch.float64)
    if n * n == samples:
        cells = torch.arange(samples, dtype=torch.float64)
        cell_xy = torch.stack([cells % n, torch.div(cells, n, rounding_mode="floor")], dim=-1)
        return (cell_xy[None] + jitter) / n
    perm_x = torch.argsort(torch.rand((num_pixels, samples), generator=generator), dim=1).to(torch.float64)
    perm_y = torch.argsort(torch.rand((num_pixels, samples), generator=generator), dim=1).to(torch.float64)
    return (torch.stack([perm_x, perm_y], dim=-1) + jitter) / samples


def _pairing_stride(samples: int) -> int:
    """An integer near 0.618 * samples that is coprime with ``samples`` (so i -> stride * i mod S is a
    permutation that sends neighbouring pixel strata to distant lens strata)."""
    stride = max(1, int(round(0.6180339887 * samples)))
    while math.gcd(stride, samples) != 1:
        stride += 1
    return stride


def concentric_disk(square: Tensor) -> Tensor:
    """Shirley-Chiu concentric map of [0, 1)^2 onto the unit disk (area-preserving, keeps strata).

    Args:
        square: (..., 2). Returns: (..., 2) points with norm <= 1.
    """
    a = 2.0 * square[..., 0] - 1.0
    b = 2.0 * square[..., 1] - 1.0
    use_a = a.abs() > b.abs()
    # where both are 0 the radius is 0 and the angle does not matter (no division happens)
    safe_a = torch.where(a == 0, torch.ones_like(a), a)
    safe_b = torch.where(b == 0, torch.ones_like(b), b)
    radius = torch.where(use_a, a, b)
    angle = torch.where(use_a, (math.pi / 4) * (b / safe_a), (math.pi / 2) - (math.pi / 4) * (a / safe_b))
    return torch.stack([radius * torch.cos(angle), radius * torch.sin(angle)], dim=-1)


def _camera_rays(camera: Camera, pixel_xy: Tensor, lens_xy: Tensor | None, lens: ThinLens | None) -> tuple[Tensor, Tensor]:
    """World rays for image points (R, 2) (x right, y down, pixels) and lens points (R, 2) on the unit disk.

    Returns origins (R, 3), directions (R, 3) float32 (camera-frame z component of direction: -1 for
    pinhole rays, -F for thin-lens rays).
    """
    c2w = torch.from_numpy(camera.c2w_array()).to(pixel_xy.dtype)
    w, h, f = camera.width, camera.height, camera.focal_px
    dir_cam = torch.stack(
        [(pixel_xy[:, 0] - w / 2.0) / f, -(pixel_xy[:, 1] - h / 2.0) / f, -torch.ones_like(pixel_xy[:, 0])], dim=-1
    )
    origin_cam = torch.zeros_like(dir_cam)
    if lens is not None and lens.aperture_diameter > 0:
        focus_point = dir_cam * lens.focus_distance
        origin_cam = torch.cat([lens_xy * (lens.aperture_diameter / 2.0), torch.zeros_like(lens_xy[:, :1])], dim=-1)
        dir_cam = focus_point - origin_cam
    origins = origin_cam @ c2w[:, :3].T + c2w[:, 3]
    directions = dir_cam @ c2w[:, :3].T
    return origins.float(), directions.float()


def screen_row_bounds(scene: CompiledScene, camera: Camera, lens: ThinLens | None) -> np.ndarray:
    """Conservative image-row interval (n_prims, 2) each primitive can contribute to.

    The pinhole projections of the 8 corners of the primitive's world box bound its image; a thin lens
    spreads a point at depth z over a disc of radius K |1/z - 1/F| around its projection, largest at
    an end of the box's depth range. Primitives behind the camera plane get the whole image.
    """
    c2w = camera.c2w_array()
    rot, centre = c2w[:, :3], c2w[:, 3]
    boxes = scene.world_bounds()
    out = np.empty((boxes.shape[0], 2))
    k = 0.0 if lens is None else lens.coc_slope_px(camera.focal_px)
    for i, (lo, hi) in enumerate(boxes):
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        cam = (corners - centre) @ rot  # camera-frame coordinates
        depth = -cam[:, 2]
        if depth.min() <= 1e-6:
            out[i] = (-math.inf, math.inf)
            continue
        rows = camera.height / 2.0 - camera.focal_px * cam[:, 1] / depth
        spread = 0.0
        if k > 0:
            spread = k * max(abs(1.0 / depth.min() - 1.0 / lens.focus_distance),
                             abs(1.0 / depth.max() - 1.0 / lens.focus_distance))
        out[i] = (rows.min() - spread - CULL_MARGIN_PX, rows.max() + spread + CULL_MARGIN_PX)
    return out


def render(
    scene: CompiledScene,
    camera: Camera,
    lens: ThinLens | None,
    samples: int,
    seed: int,
    pixel_ids: Tensor | None = None,
    return_max_coc: bool = False,
) -> Tensor | tuple[Tensor, Tensor]:
    """Monte-Carlo render in linear radiance.

    Args:
        scene: what to render. camera: where from. lens: thin lens, or None (or D = 0) for a pinhole.
        samples: rays per pixel (stratified pixel and lens positions).
        seed: random seed (the same seed gives the same image).
        pixel_ids: optional (P,) flat pixel indices (row * W + col) to render; default all.
        return_max_coc: also return, per pixel, the largest CoC radius (pixels) among the points its
            rays hit, ``K |1/z - 1/F|`` (0 for a pinhole): (H, W) or (P,).
    Returns:
        (H, W, 3) float32 linear radiance, or (P, 3) when ``pixel_ids`` is given.
    """
    if samples < 1:
        raise ValueError(f"samples={samples} must be >= 1")
    h, w = camera.height, camera.width
    ids = torch.arange(h * w) if pixel_ids is None else pixel_ids.long()
    out = torch.empty((ids.numel(), 3), dtype=torch.float32)
    max_coc = torch.zeros((ids.numel(),), dtype=torch.float32) if return_max_coc else None
    thin = lens is not None and lens.aperture_diameter > 0
    back = torch.from_numpy(camera.c2w_array()[:, 2]).float()
    per_chunk = max(1, RAYS_PER_CHUNK // samples)
    row_bounds = screen_row_bounds(scene, camera, lens)
    for chunk, start in enumerate(range(0, ids.numel(), per_chunk)):
        sel = ids[start : start + per_chunk]
        p = sel.numel()
        row_lo, row_hi = int(sel.min()) // w, int(sel.max()) // w + 1
        active = [i for i, (lo, hi) in enumerate(row_bounds) if hi >= row_lo and lo <= row_hi]
        gen = torch.Generator().manual_seed(int(seed) * 1_000_003 + chunk)
        sub = stratified_unit_square(p, samples, gen)  # (p, S, 2) pixel positions
        lens_sq = stratified_unit_square(p, samples, gen)
        pairing = torch.argsort(torch.rand((p, samples), generator=gen), dim=1)
        lens_sq = torch.gather(lens_sq, 1, pairing[..., None].expand(p, samples, 2))
        base = torch.stack([(sel % w).to(torch.float64), torch.div(sel, w, rounding_mode="floor").to(torch.float64)], -1)
        pixel_xy = (base[:, None, :] + sub).reshape(-1, 2).float()
        lens_xy = concentric_disk(lens_sq.float()).reshape(-1, 2)
        origins, directions = _camera_rays(camera, pixel_xy, lens_xy, lens)
        t, _, radiance = scene.trace(origins, directions, active)
        out[start : start + p] = (radiance.double().reshape(p, samples, 3).sum(1) / samples).float()
        if max_coc is not None and thin:
            # origins lie on the lens plane, so the depth along the optical axis is t * (-(d . back))
            inv_depth = 1.0 / (t * (-(directions @ back)))  # t = inf (no hit) -> 0
            coc = lens.coc_slope_px(camera.focal_px) * (inv_depth - 1.0 / lens.focus_distance).abs()
            max_coc[start : start + p] = coc.reshape(p, samples).amax(1)
    if pixel_ids is None:
        out = out.reshape(h, w, 3)
        max_coc = None if max_coc is None else max_coc.reshape(h, w)
    return (out, max_coc) if return_max_coc else out


PILOT_SAMPLES = 16
"""Rays per pixel of the first (classification) pass of :func:`render_adaptive` (a 4 x 4 grid)."""
BLUR_MASK_DILATION_PX = 2
"""The not-in-focus mask of the pilot pass is grown by this many pixels: a few pilot rays can miss a
thin sliver of blurred occluder that the full ray bundle of a pixel does see."""
IN_FOCUS_SAMPLES = 64
"""Rays per pixel for the pixels :func:`render_adaptive` finds in focus (as many as the anti-aliased
pinhole images get)."""
IN_FOCUS_COC_PX = 0.5
"""A pixel all of whose pilot rays hit points with a CoC radius below this (pixels) is *in focus*: the
lens moves its rays by less than the pixel footprint, so its pilot samples are as good as an
anti-aliased pinhole render and it is not re-rendered. Every other pixel gets the full sample count."""


def render_adaptive(
    scene: CompiledScene,
    camera: Camera,
    lens: ThinLens | None,
    samples: int,
    seed: int,
    pilot_samples: int = PILOT_SAMPLES,
    in_focus_coc_px: float = IN_FOCUS_COC_PX,
    coc_sample_ladder: Sequence[tuple[float, int]] = (),
) -> tuple[Tensor, float]:
    """Adaptive render: a ``pilot_samples`` pass classifies pixels; those in focus (see
    :data:`IN_FOCUS_COC_PX`) get :data:`IN_FOCUS_SAMPLES` fresh rays, the others ``samples``.

    ``coc_sample_ladder``: optional ``(radius_px, rays)`` rungs in increasing radius; a blurred pixel
    whose largest pilot CoC radius (dilated like the mask) is at most a rung's radius gets that rung's
    rays instead of ``samples`` (a small disc needs fewer rays than a large one for the same noise).
    Empty (the default): every blurred pixel gets ``samples``.

    The pilot only classifies; every pixel's value comes from one fresh stratified set, so it is an
    unbiased estimate. With ``samples <= pilot_samples`` this is :func:`render`.

    Returns:
        (H, W, 3) float32 linear radiance, and the fraction of pixels that got ``samples`` rays.
    """
    if samples <= pilot_samples:
        return render(scene, camera, lens, samples, seed), 0.0
    _, max_coc = render(scene, camera, lens, pilot_samples, seed, return_max_coc=True)
    # a pixel whose pilot rays just missed a blurred occluder sits next to pixels whose rays hit it
    width = 2 * BLUR_MASK_DILATION_PX + 1
    coc = torch.nn.functional.max_pool2d(max_coc[None, None], width, stride=1, padding=BLUR_MASK_DILATION_PX)
    coc = coc[0, 0].reshape(-1)
    flat = torch.empty((coc.numel(), 3), dtype=torch.float32)
    sharp_ids = (coc <= in_focus_coc_px).nonzero().squeeze(1)
    if sharp_ids.numel():
        flat[sharp_ids] = render(scene, camera, lens, min(samples, IN_FOCUS_SAMPLES), seed + 7_919, pixel_ids=sharp_ids)
    lower = in_focus_coc_px
    for rung, (radius_px, rays) in enumerate(coc_sample_ladder, start=1):
        ids = ((coc > lower) & (coc <= radius_px)).nonzero().squeeze(1)
        if ids.numel():
            flat[ids] = render(scene, camera, lens, min(samples, int(rays)), seed + 15_838 + 7_919 * rung,
                               pixel_ids=ids)
        lower = max(lower, float(radius_px))
    blurred_ids = (coc > lower).nonzero().squeeze(1)
    if blurred_ids.numel():
        flat[blurred_ids] = render(scene, camera, lens, samples, seed + 15_838, pixel_ids=blurred_ids)
    frac = float(blurred_ids.numel()) / float(coc.numel())
    return flat.reshape(camera.height, camera.width, 3), frac


def render_depth(scene: CompiledScene, camera: Camera) -> Tensor:
    """Pinhole depth map: z along the optical axis of the nearest hit through each pixel centre.

    Returns:
        (H, W) float32 (inf where no surface is hit).
    """
    h, w = camera.height, camera.width
    jj, ii = torch.meshgrid(torch.arange(w, dtype=torch.float64), torch.arange(h, dtype=torch.float64), indexing="xy")
    pixel_xy = torch.stack([jj.reshape(-1) + 0.5, ii.reshape(-1) + 0.5], -1)
    origins, directions = _camera_rays(camera, pixel_xy, None, None)
    back = torch.from_numpy(camera.c2w_array()[:, 2]).float()
    depth = torch.empty(h * w, dtype=torch.float32)
    for start in range(0, h * w, RAYS_PER_CHUNK):
        o, d = origins[start : start + RAYS_PER_CHUNK], directions[start : start + RAYS_PER_CHUNK]
        t, _, _ = scene.trace(o, d)
        depth[start : start + RAYS_PER_CHUNK] = t * (-(d @ back))
    return depth.reshape(h, w)
