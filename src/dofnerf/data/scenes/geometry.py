"""Procedural scene primitives and ray intersection (vectorised torch, with a float64 python reference).

Two primitives cover the built-in scenes:

- :class:`Quad`: a textured parallelogram ``origin + u * edge_u + v * edge_v`` (u, v in [0, 1]) with an
  optional cut-out mask (``disk``, ``flower``, ``horse``), giving occlusion edges when fronto-parallel
  (cards) and continuous depth when slanted (floors, walls).
- :class:`Sphere`: a textured sphere (the texture is a decal projected along the z axis) with baked,
  view-independent shading and an optional baked specular-like highlight: continuous depth and curved
  occlusion edges.

Radiance is emissive and view-independent (what a NeRF can represent exactly), in *linear* units; a
``gain`` above 1 makes texture highlights brighter than the sensor's white (they saturate in focus and
stay bright when spread into bokeh discs).

:func:`trace` finds the nearest hit of a batch of rays and its radiance; :func:`trace_reference` is the
slow, obviously-correct float64 per-ray loop that tests compare it against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence, Union

import numpy as np
import torch
from torch import Tensor

from dofnerf.data.scenes.textures import load_texture

RAY_T_MIN = 1e-4
"""Smallest accepted ray parameter: hits closer than this to the ray origin (self-intersections, the
lens plane itself) are ignored. Scene surfaces are at least 0.5 units from every camera."""
PARALLEL_DENOM_EPS = 1e-9
"""|direction . normal| below which a ray counts as parallel to a quad's plane (no hit; avoids a
division by zero)."""
SPHERE_AMBIENT = 0.35
"""Fraction of a sphere's texture radiance that is unshaded (the rest follows a fixed key light)."""
SPHERE_KEY_LIGHT = (-0.4, 0.55, 0.73)
"""Direction (towards the light, world axes) of the baked key light on spheres."""
TEXELS_PER_PIXEL = 1.0
"""Texture prefilter: a texture is resized to about this many texels per image pixel at the nearest
depth its primitive is seen at (enough for bilinear lookups, small enough not to alias)."""

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Quad:
    """A textured parallelogram.

    Attributes:
        origin: world position of the (u, v) = (0, 0) corner (the bottom-left of the texture).
        edge_u: world vector from (0, 0) to (1, 0) (texture's left-to-right).
        edge_v: world vector from (0, 0) to (0, 1) (texture's bottom-to-top).
        texture: name from :data:`~dofnerf.data.scenes.textures.TEXTURE_LOADERS`, or None for ``color``.
        color: constant linear radiance used when ``texture`` is None (and as a multiplier otherwise).
        gain: radiance multiplier (above 1: brighter than white, saturates the sensor).
        mask: cut-out shape in (u, v): ``rect`` (none), ``disk``, ``flower`` or ``horse``.
        crop: (u0, v0, u1, v1) part of the texture (fractions, v from the bottom) mapped on the quad.
    """

    origin: Vec3
    edge_u: Vec3
    edge_v: Vec3
    texture: Optional[str] = None
    color: Vec3 = (1.0, 1.0, 1.0)
    gain: float = 1.0
    mask: str = "rect"
    crop: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)


@dataclass(frozen=True)
class Sphere:
    """A textured sphere with baked shading.

    Attributes:
        centre, radius: world geometry.
        texture / color / gain: as for :class:`Quad`; the texture is projected along z onto the sphere.
        highlight: peak linear radiance of a baked specular-like spot (0: none), added to the colour.
        highlight_sharpness: exponent of the spot, larger is smaller (cos^sharpness falloff).
    """

    centre: Vec3
    radius: float
    texture: Optional[str] = None
    color: Vec3 = (1.0, 1.0, 1.0)
    gain: float = 1.0
    highlight: float = 0.0
    highlight_sharpness: float = 60.0


Primitive = Union[Quad, Sphere]
MASKS = ("rect", "disk", "flower", "horse")


def _v(x: Sequence[float]) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def mask_inside(mask: str, u: Tensor, v: Tensor) -> Tensor:
    """Whether (u, v) in [0, 1]^2 lies inside the cut-out shape ``mask``; bool, shape of u."""
    if mask == "rect":
        return torch.ones_like(u, dtype=torch.bool)
    du, dv = u - 0.5, v - 0.5
    if mask == "disk":
        return du * du + dv * dv <= 0.25
    if mask == "flower":
        radius = torch.sqrt(du * du + dv * dv)
        angle = torch.atan2(dv, du)
        return radius <= 0.5 * (0.72 + 0.28 * torch.cos(5.0 * angle))
    if mask == "horse":
        image = _horse_mask()
        h, w = image.shape
        col = (u * w).long().clamp(0, w - 1)
        row = ((1.0 - v) * h).long().clamp(0, h - 1)
        return image[row, col]
    raise ValueError(f"unknown mask {mask!r}; known: {MASKS}")


_HORSE: list[Tensor] = []


def _horse_mask() -> Tensor:
    if not _HORSE:
        import skimage.data as sd  # scikit-image loads in about a second; only scene generation needs it

        _HORSE.append(torch.from_numpy(~np.asarray(sd.horse(), dtype=bool)))  # True on the horse
    return _HORSE[0]


class CompiledScene:
    """Primitives with their textures loaded and prefiltered for one image size (torch tensors).

    Args:
        primitives: the scene.
        focal_px: focal length of the cameras that will see it (sets the texture prefilter).
        camera_z: z of the camera plane (cameras look down -z).
        background: linear radiance of rays that hit nothing.
    """

    def __init__(self, primitives: Sequence[Primitive], focal_px: float, camera_z: float = 0.0,
                 background: Vec3 = (0.0, 0.0, 0.0)):
        self.primitives = list(primitives)
        self.background = torch.tensor(background, dtype=torch.float32)
        self.textures: list[Optional[Tensor]] = []
        for prim in self.primitives:
            if prim.texture is None:
                self.textures.append(None)
                continue
            extent_px = _projected_extent_px(prim, focal_px, camera_z)
            crop_w = (prim.crop[2] - prim.crop[0]) if isinstance(prim, Quad) else 1.0
            width = int(math.ceil(TEXELS_PER_PIXEL * extent_px / max(crop_w, 1e-3)))
            self.textures.append(torch.from_numpy(np.array(load_texture(prim.texture, max_width=max(width, 4)))))

    def trace(self, origins: Tensor, directions: Tensor, active: Sequence[int] | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """Nearest hits: see :func:`trace`."""
        return trace(self, origins, directions, active)

    def world_bounds(self) -> np.ndarray:
        """(n_prims, 2, 3) axis-aligned world bounding boxes (min corner, max corner)."""
        boxes = []
        for prim in self.primitives:
            if isinstance(prim, Sphere):
                c = _v(prim.centre)
                boxes.append(np.stack([c - prim.radius, c + prim.radius]))
            else:
                corners = np.stack([_v(prim.origin) + a * _v(prim.edge_u) + b * _v(prim.edge_v)
                                    for a in (0, 1) for b in (0, 1)])
                boxes.append(np.stack([corners.min(0), corners.max(0)]))
        return np.stack(boxes)


def _projected_extent_px(prim: Primitive, focal_px: float, camera_z: float) -> float:
    """About how many pixels the primitive's texture width spans where it is nearest to the cameras."""
    if isinstance(prim, Sphere):
        depth = max(camera_z - prim.centre[2] - prim.radius, 1e-3)
        return 2.0 * prim.radius * focal_px / depth
    corners = [_v(prim.origin) + a * _v(prim.edge_u) + b * _v(prim.edge_v) for a in (0, 1) for b in (0, 1)]
    depth = max(min(camera_z - c[2] for c in corners), 1e-3)
    return float(np.linalg.norm(prim.edge_u)) * focal_px / depth


def _dot(a: Tensor, b: Tensor) -> Tensor:
    return (a * b).sum(-1)


def intersect_quad(quad: Quad, origins: Tensor, directions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Ray-parallelogram intersection.

    Args:
        origins, directions: (R, 3) float rays (directions need not be unit).
    Returns:
        t (R,) ray parameter of the hit (inf where missed), hit (R,) bool, u (R,), v (R,) quad coordinates.
    """
    if quad.edge_u[1] == quad.edge_u[2] == 0.0 and quad.edge_v[0] == quad.edge_v[2] == 0.0:
        return _intersect_fronto_quad(quad, origins, directions)
    dtype = origins.dtype
    p0 = torch.tensor(quad.origin, dtype=dtype)
    eu = torch.tensor(quad.edge_u, dtype=dtype)
    ev = torch.tensor(quad.edge_v, dtype=dtype)
    normal = torch.linalg.cross(eu, ev)
    guu, guv, gvv = float(eu @ eu), float(eu @ ev), float(ev @ ev)
    det = guu * gvv - guv * guv
    dual_u = (gvv * eu - guv * ev) / det
    dual_v = (guu * ev - guv * eu) / det
    denom = directions @ normal
    ok = denom.abs() > PARALLEL_DENOM_EPS
    t = ((p0 - origins) @ normal) / torch.where(ok, denom, torch.ones_like(denom))
    rel = origins + t[:, None] * directions - p0
    u = rel @ dual_u
    v = rel @ dual_v
    hit = ok & (t > RAY_T_MIN) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
    if quad.mask != "rect":
        hit = hit & mask_inside(quad.mask, u.clamp(0, 1), v.clamp(0, 1))
    return torch.where(hit, t, torch.full_like(t, math.inf)), hit, u, v


def _intersect_fronto_quad(quad: Quad, origins: Tensor, directions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Fast path of :func:`intersect_quad` for a quad with edge_u along x and edge_v along y."""
    dz = directions[:, 2]
    ok = dz.abs() > PARALLEL_DENOM_EPS
    t = (quad.origin[2] - origins[:, 2]) / torch.where(ok, dz, torch.ones_like(dz))
    u = (origins[:, 0] + t * directions[:, 0] - quad.origin[0]) / quad.edge_u[0]
    v = (origins[:, 1] + t * directions[:, 1] - quad.origin[1]) / quad.edge_v[1]
    hit = ok & (t > RAY_T_MIN) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
    if quad.mask != "rect":
        hit = hit & mask_inside(quad.mask, u.clamp(0, 1), v.clamp(0, 1))
    return torch.where(hit, t, torch.full_like(t, math.inf)), hit, u, v


def intersect_sphere(sphere: Sphere, origins: Tensor, directions: Tensor) -> tuple[Tensor, Tensor]:
    """Nearest (entering) ray-sphere intersection.

    Args:
        origins, directions: (R, 3) rays (directions need not be unit).
    Returns:
        t (R,) (inf where missed), hit (R,) bool.
    """
    centre = torch.tensor(sphere.centre, dtype=origins.dtype)
    oc = origins - centre
    a = _dot(directions, directions)
    b = _dot(oc, directions)
    c = _dot(oc, oc) - sphere.radius**2
    disc = b * b - a * c
    t = (-b - torch.sqrt(disc.clamp_min(0.0))) / a
    hit = (disc >= 0) & (t > RAY_T_MIN)
    return torch.where(hit, t, torch.full_like(t, math.inf)), hit


def sample_texture(texture: Tensor, x: Tensor, y: Tensor) -> Tensor:
    """Bilinear lookup with clamp-to-edge.

    Args:
        texture: (Ht, Wt, 3) linear radiance.
        x, y: (R,) continuous texel coordinates (x right, y down; texel centres at integer + 0.5).
    Returns:
        (R, 3) radiance.
    """
    h, w = texture.shape[:2]
    fx = (x - 0.5).clamp(0, w - 1)
    fy = (y - 0.5).clamp(0, h - 1)
    x0 = fx.floor().long().clamp(0, w - 1)
    y0 = fy.floor().long().clamp(0, h - 1)
    x1 = (x0 + 1).clamp(max=w - 1)
    y1 = (y0 + 1).clamp(max=h - 1)
    ax = (fx - x0.to(fx.dtype))[:, None].to(texture.dtype)
    ay = (fy - y0.to(fy.dtype))[:, None].to(texture.dtype)
    flat = texture.reshape(-1, 3)
    top = flat[y0 * w + x0] * (1 - ax) + flat[y0 * w + x1] * ax
    bottom = flat[y1 * w + x0] * (1 - ax) + flat[y1 * w + x1] * ax
    return top * (1 - ay) + bottom * ay


def _albedo(prim: Primitive, texture: Optional[Tensor], u: Tensor, v: Tensor) -> Tensor:
    """Texture (or constant colour) times colour times gain at surface coordinates (u, v) in [0, 1]."""
    color = torch.tensor(prim.color, dtype=torch.float32) * float(prim.gain)
    if texture is None:
        return color.expand(u.shape[0], 3)
    h, w = texture.shape[:2]
    if isinstance(prim, Quad):
        u0, v0, u1, v1 = prim.crop
        u = u0 + u * (u1 - u0)
        v = v0 + v * (v1 - v0)
    return sample_texture(texture, u * w, (1.0 - v) * h) * color


def shade(scene: CompiledScene, index: int, points: Tensor, u: Tensor, v: Tensor) -> Tensor:
    """Linear radiance of primitive ``index`` at hit points (R, 3) with quad coordinates (u, v) -> (R, 3)."""
    prim = scene.primitives[index]
    texture = scene.textures[index]
    if isinstance(prim, Quad):
        return _albedo(prim, texture, u, v)
    centre = torch.tensor(prim.centre, dtype=points.dtype)
    normal = (points - centre) / prim.radius
    nu = (normal[:, 0] * 0.5 + 0.5).clamp(0, 1).float()
    nv = (normal[:, 1] * 0.5 + 0.5).clamp(0, 1).float()
    light = torch.tensor(SPHERE_KEY_LIGHT, dtype=points.dtype)
    light = light / light.norm()
    cos_l = (normal @ light).clamp_min(0.0).float()
    rgb = _albedo(prim, texture, nu, nv) * (SPHERE_AMBIENT + (1.0 - SPHERE_AMBIENT) * cos_l)[:, None]
    if prim.highlight > 0:
        rgb = rgb + (prim.highlight * cos_l ** prim.highlight_sharpness)[:, None]
    return rgb


def trace(scene: CompiledScene, origins: Tensor, directions: Tensor,
          active: Sequence[int] | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """Nearest hit of every ray and its radiance.

    Args:
        scene: compiled primitives.
        origins, directions: (R, 3) rays (float32 or float64; directions need not be unit).
        active: indices of the primitives to test (the caller guarantees the others cannot be hit);
            default all.
    Returns:
        t (R,) ray parameter of the nearest hit (inf: no hit), index (R,) int64 primitive (-1: none),
        radiance (R, 3) float32 linear (the background where nothing is hit).
    """
    n = origins.shape[0]
    best_t = torch.full((n,), math.inf, dtype=origins.dtype)
    best_i = torch.full((n,), -1, dtype=torch.long)
    best_u = torch.zeros((n,), dtype=origins.dtype)
    best_v = torch.zeros((n,), dtype=origins.dtype)
    indices = range(len(scene.primitives)) if active is None else list(active)
    for k in indices:
        prim = scene.primitives[k]
        if isinstance(prim, Quad):
            t, _, u, v = intersect_quad(prim, origins, directions)
        else:
            t, _ = intersect_sphere(prim, origins, directions)
            u = v = None
        closer = t < best_t
        best_t = torch.where(closer, t, best_t)
        best_i = torch.where(closer, torch.full_like(best_i, k), best_i)
        if u is not None:
            best_u = torch.where(closer, u, best_u)
            best_v = torch.where(closer, v, best_v)
    radiance = scene.background.expand(n, 3).clone()
    for k in indices:
        sel = (best_i == k).nonzero().squeeze(1)
        if sel.numel() == 0:
            continue
        points = origins[sel] + best_t[sel, None] * directions[sel]
        radiance[sel] = shade(scene, k, points, best_u[sel].float().clamp(0, 1), best_v[sel].float().clamp(0, 1))
    return best_t, best_i, radiance


def trace_reference(primitives: Sequence[Primitive], origin: Sequence[float], direction: Sequence[float]) -> tuple[float, int]:
    """Slow float64 reference for one ray: (t of the nearest hit or inf, primitive index or -1)."""
    o, d = _v(origin), _v(direction)
    best_t, best_i = math.inf, -1
    for k, prim in enumerate(primitives):
        if isinstance(prim, Quad):
            p0, eu, ev = _v(prim.origin), _v(prim.edge_u), _v(prim.edge_v)
            normal = np.cross(eu, ev)
            denom = float(d @ normal)
            if abs(denom) <= PARALLEL_DENOM_EPS:
                continue
            t = float((p0 - o) @ normal) / denom
            # solve hit - p0 = u eu + v ev by least squares (exact: the point is on the plane)
            uv, *_ = np.linalg.lstsq(np.stack([eu, ev], axis=1), o + t * d - p0, rcond=None)
            u, v = float(uv[0]), float(uv[1])
            inside = 0 <= u <= 1 and 0 <= v <= 1
            if inside and prim.mask != "rect":
                inside = bool(mask_inside(prim.mask, torch.tensor([u], dtype=torch.float64),
                                          torch.tensor([v], dtype=torch.float64))[0])
        else:
            oc = o - _v(prim.centre)
            a, b, c = float(d @ d), float(oc @ d), float(oc @ oc) - prim.radius**2
            disc = b * b - a * c
            if disc < 0:
                continue
            t = (-b - math.sqrt(disc)) / a
            inside = True
        if inside and t > RAY_T_MIN and t < best_t:
            best_t, best_i = t, k
    return best_t, best_i
