"""Training batches as stateless functions of (seed, global step).

Every sampler draws its batch for step ``s`` from a fresh ``torch.Generator`` seeded with
:func:`step_seed` (seed, s), so a resumed run gets exactly the batches it would have had, in any
order, on any worker.

- :class:`RaySampler` (stage 1): uniform random pixels over all training images.
- :class:`PatchSampler` (stage 2): one ``patch_size`` x ``patch_size`` patch of one training image per
  step, from anchors on a grid. Default: **top-left anchors with stride 16**: the top-left convention is
  what the released code does (it uses stride 15), and 16 is the supplement's N_anchor; stride 15 and
  ``anchor_mode="center"`` (the paper's wording: anchors are patch centres) are one argument away.
  Anchors past the border are clamped so that the patch stays inside the image, then de-duplicated,
  so every distinct patch is equally likely. The (image, anchor) list is shuffled each epoch
  (epoch = joint_step // number of patches) by a permutation seeded by (seed, epoch).
- :func:`sparse_depth_targets` / :class:`SparseDepthSampler`: COLMAP points projected into training
  views with depth targets and DS-NeRF error weights.
"""

from __future__ import annotations

from typing import Optional

import torch
from torch import Tensor

from dofnerf.data.rays import PIXEL_CENTER, image_rays, make_rays, pose_rays, scene_rays, world_z_to_ndc_t  # noqa: F401
from dofnerf.api import Rays
from dofnerf.data.scene import SceneData
from dofnerf.errors import ConfigError

SEED_STEP_MULTIPLIER = 1_000_003
"""Generator seed = seed * SEED_STEP_MULTIPLIER + step (a prime larger than any run's step count)."""

EPOCH_SEED_OFFSET = 0x5EED_0000_0000
"""Added to the epoch's generator seed so patch permutations never share a seed with a step's draw."""

RAY_TABLE_MAX_RAYS = 2**21
""":class:`RayTable` precomputes every training pixel's ray when there are at most this many (about
100 MB of float32 at 2**21): a step then gathers its batch (random rays or a patch) from the table
instead of building rays (about 40 small tensor ops per batch, 2-3% of a grid backbone CPU step).
Larger scenes build each batch's rays as it is drawn."""

SPARSE_MIN_DEPTH = 1e-6
"""Points with camera depth below this (working units) are behind or on the camera and are dropped
(guards the division by depth in the projection)."""

SPARSE_MIN_MEAN_ERROR = 1e-6
"""Floor on the mean reprojection error used to normalise DS-NeRF weights (guards all-zero errors)."""


def step_seed(seed: int, step: int) -> int:
    """The generator seed for ``step`` of a run with ``seed``."""
    return int(seed) * SEED_STEP_MULTIPLIER + int(step)


def step_generator(seed: int, step: int, offset: int = 0) -> torch.Generator:
    generator = torch.Generator()
    generator.manual_seed(step_seed(seed, step) + offset)
    return generator


def _check_positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{name}={value!r}: expected a positive int")
    return value


class RayTable:
    """Every training pixel's ray, precomputed when the scene has at most :data:`RAY_TABLE_MAX_RAYS`
    of them, so that the samplers gather a batch instead of building its rays; larger scenes build each
    batch's rays as it is drawn (the same rays either way: tested against :func:`scene_rays`).

    One table serves both samplers of a run (:class:`dofnerf.data.datamodule.DofDataModule`).
    """

    def __init__(self, scene: SceneData) -> None:
        self.scene = scene
        train_ids = scene.train_ids.to(torch.int64)
        self.table: Optional[Rays] = None
        # rows slot * H * W + y * W + x, slot = position in train_ids
        if train_ids.numel() * scene.height * scene.width <= RAY_TABLE_MAX_RAYS:
            self.table = Rays.cat([image_rays(scene, int(i)) for i in train_ids])
            self.slot_of_image = torch.full((int(scene.images.shape[0]),), -1, dtype=torch.int64)
            self.slot_of_image[train_ids] = torch.arange(train_ids.numel())

    def rays(self, image_ids: Tensor, pixels: Tensor) -> Rays:
        """Rays of images ``image_ids`` (N,) at pixels (N, 2) (x, y)."""
        if self.table is not None:
            slots = self.slot_of_image[image_ids]
            if bool((slots >= 0).all()):
                return self.table[(slots * self.scene.height + pixels[:, 1]) * self.scene.width + pixels[:, 0]]
        return scene_rays(self.scene, image_ids, pixels)


class RaySampler:
    """Stage 1: ``batch_size`` rays drawn uniformly over all training pixels.

    ``sample(step)`` -> dict(rays=Rays (N), rgb=(N, 3), image_index=(N,) int64, pixel=(N, 2) int64 (x, y)).
    ``ray_table``: the scene's :class:`RayTable` (shared with the patch sampler); None builds one.
    """

    def __init__(self, scene: SceneData, batch_size: int, seed: int = 0, *, ray_table: Optional[RayTable] = None):
        self.scene = scene
        self.batch_size = _check_positive_int("batch_size", batch_size)
        self.seed = int(seed)
        self.train_ids = scene.train_ids.to(torch.int64)
        if self.train_ids.numel() == 0:
            raise ConfigError("RaySampler: the scene has no training views")
        self.pixels_per_image = scene.height * scene.width
        self.ray_table = ray_table if ray_table is not None else RayTable(scene)

    def sample(self, step: int, image_ids: Optional[Tensor] = None) -> dict:
        """The batch of ``step``; ``image_ids`` (K,) restricts the draw to those training images (the
        joint phase's in-focus images), else every training image."""
        generator = step_generator(self.seed, step)
        pool = self.train_ids if image_ids is None else torch.as_tensor(image_ids, dtype=torch.int64).flatten()
        if pool.numel() == 0:
            raise ValueError("RaySampler.sample: image_ids is empty")
        total = pool.numel() * self.pixels_per_image
        flat = torch.randint(total, (self.batch_size,), generator=generator)
        image_ids = pool[flat // self.pixels_per_image]
        within = flat % self.pixels_per_image
        pixels = torch.stack([within % self.scene.width, within // self.scene.width], dim=-1)
        rgb = self.scene.images[image_ids, pixels[:, 1], pixels[:, 0]]
        return {
            "rays": self.ray_table.rays(image_ids, pixels),
            "rgb": rgb,
            "image_index": image_ids,
            "pixel": pixels,
        }


def anchor_positions(size: int, patch_size: int, stride: int, mode: str) -> Tensor:
    """Top-left coordinates (1-D, sorted, unique) of patches along one image axis.

    ``topleft``: grid points 0, stride, 2 * stride, ... < size are top-left corners; ``center``: grid
    points stride // 2 + k * stride < size are patch centres (top-left = centre - patch_size // 2).
    Both are clamped to [0, size - patch_size].
    """
    if mode == "topleft":
        grid = torch.arange(0, size, stride)
    elif mode == "center":
        grid = torch.arange(stride // 2, size, stride) - patch_size // 2
    else:
        raise ConfigError(f"anchor_mode={mode!r}: expected 'topleft' or 'center'")
    return torch.unique(grid.clamp(0, size - patch_size))


class PatchSampler:
    """Stage 2: one patch of one training image per step.

    ``sample(joint_step)`` -> dict(rays=Rays (P * P, row-major), rgb=(P, P, 3), image_index=int,
    anchor=(y0, x0) top-left pixel). ``joint_step`` counts from 0 at the start of stage 2.
    ``ray_table``: the scene's :class:`RayTable` (shared with the ray sampler); None builds one.
    """

    def __init__(
        self,
        scene: SceneData,
        patch_size: int = 48,
        anchor_stride: int = 16,
        anchor_mode: str = "topleft",
        seed: int = 0,
        *,
        ray_table: Optional[RayTable] = None,
    ):
        self.scene = scene
        self.patch_size = _check_positive_int("patch_size", patch_size)
        self.anchor_stride = _check_positive_int("anchor_stride", anchor_stride)
        if patch_size > scene.height or patch_size > scene.width:
            raise ConfigError(
                f"patch_size={patch_size} is larger than the images ({scene.width}x{scene.height}); "
                "expected patch_size <= min(height, width) (lower it or load a smaller factor)"
            )
        self.anchor_mode = anchor_mode
        self.seed = int(seed)
        ys = anchor_positions(scene.height, patch_size, anchor_stride, anchor_mode)
        xs = anchor_positions(scene.width, patch_size, anchor_stride, anchor_mode)
        yy, xx = torch.meshgrid(ys, xs, indexing="ij")
        anchors = torch.stack([yy.reshape(-1), xx.reshape(-1)], dim=-1)  # (A, 2) (y0, x0)
        train = scene.train_ids.to(torch.int64)
        if train.numel() == 0:
            raise ConfigError("PatchSampler: the scene has no training views")
        self.pairs_image = train.repeat_interleave(anchors.shape[0])  # (T * A,)
        self.pairs_anchor = anchors.repeat(train.numel(), 1)  # (T * A, 2)
        self.num_patches = int(self.pairs_image.numel())
        offsets = torch.arange(patch_size)
        oy, ox = torch.meshgrid(offsets, offsets, indexing="ij")
        self._offsets = torch.stack([ox.reshape(-1), oy.reshape(-1)], dim=-1)  # (P*P, 2) (x, y)
        self._perm_epoch: Optional[int] = None
        self._perm: Optional[Tensor] = None
        self.ray_table = ray_table if ray_table is not None else RayTable(scene)

    def permutation(self, epoch: int) -> Tensor:
        """The shuffled order of (image, anchor) pairs for ``epoch`` (cached for the current epoch)."""
        if self._perm_epoch != epoch:
            generator = step_generator(self.seed, epoch, offset=EPOCH_SEED_OFFSET)
            self._perm = torch.randperm(self.num_patches, generator=generator)
            self._perm_epoch = epoch
        return self._perm

    def pair(self, joint_step: int) -> tuple[int, tuple[int, int]]:
        """(image index, (y0, x0)) of the patch for ``joint_step``."""
        epoch, position = divmod(int(joint_step), self.num_patches)
        k = int(self.permutation(epoch)[position])
        y0, x0 = (int(v) for v in self.pairs_anchor[k])
        return int(self.pairs_image[k]), (y0, x0)

    def sample(self, joint_step: int) -> dict:
        image_index, (y0, x0) = self.pair(joint_step)
        p = self.patch_size
        pixels = self._offsets + torch.tensor([x0, y0])
        ids = torch.full((p * p,), image_index, dtype=torch.int64)
        return {
            "rays": self.ray_table.rays(ids, pixels),
            "rgb": self.scene.images[image_index, y0 : y0 + p, x0 : x0 + p],
            "image_index": image_index,
            "anchor": (y0, x0),
        }


# --------------------------------------------------------------------------------------------------
# sparse depth (DS-NeRF)


def ds_nerf_weights(error: Tensor) -> Tensor:
    """DS-NeRF's per-point confidence: 2 exp(-(error / mean error)^2), (M,) -> (M,)."""
    mean = error.mean().clamp_min(SPARSE_MIN_MEAN_ERROR) if error.numel() else torch.tensor(1.0)
    return 2.0 * torch.exp(-((error / mean) ** 2))


def project_points(c2w: Tensor, xyz: Tensor, height: int, width: int, focal_px: float) -> tuple[Tensor, Tensor]:
    """Project world points into one camera (inverse of :func:`dofnerf.data.rays.camera_directions`).

    Args:
        c2w: (3, 4) camera-to-world (OpenGL). xyz: (M, 3) world points.
    Returns:
        pixels (M, 2) float (x, y) in pixel index units (pixel (i, j)'s centre is (i, j); subtract
        nothing more to get rays through them) and depth (M,) along the viewing axis (positive in front).
    """
    rot, centre = c2w[:, :3], c2w[:, 3]
    cam = (xyz - centre) @ rot  # (M, 3) camera coordinates: R^T (x - c)
    depth = -cam[:, 2]
    safe = depth.clamp_min(SPARSE_MIN_DEPTH)
    x = cam[:, 0] / safe * focal_px + width * 0.5 - PIXEL_CENTER
    y = -cam[:, 1] / safe * focal_px + height * 0.5 - PIXEL_CENTER
    return torch.stack([x, y], dim=-1), depth


def sparse_depth_targets(scene: SceneData) -> Optional[dict[int, dict[str, Tensor]]]:
    """Per training image, the sparse COLMAP points visible in it, projected.

    Returns None when the scene has no sparse points; else ``{image_index: dict(pixel=(M_i, 2) float
    (x, y), depth=(M_i,) camera depth in working units, t=(M_i,) target ray parameter (NDC t when
    scene.ndc, else the metric ray parameter, which equals the camera depth for these rays),
    weight=(M_i,), error=(M_i,) pixels, point=(M_i,) int64 point index)}``. Points behind the camera or
    projecting outside the image are dropped.
    """
    sp = scene.sparse_points
    if not sp:
        return None
    xyz = sp["xyz"].to(torch.float64)
    error = sp["error"].to(torch.float64)
    weights = ds_nerf_weights(error)
    out: dict[int, dict[str, Tensor]] = {}
    for i in scene.train_ids.tolist():
        idx = torch.as_tensor(sp["visibility"][i], dtype=torch.int64)
        c2w = scene.poses[i].to(torch.float64)
        pixels, depth = project_points(c2w, xyz[idx], scene.height, scene.width, scene.focal_px)
        keep = (
            (depth > SPARSE_MIN_DEPTH)
            & (pixels[:, 0] >= 0)
            & (pixels[:, 0] <= scene.width - 1)
            & (pixels[:, 1] >= 0)
            & (pixels[:, 1] <= scene.height - 1)
        )
        idx, pixels, depth = idx[keep], pixels[keep], depth[keep]
        if scene.ndc:
            t = world_z_to_ndc_t(xyz[idx, 2], scene.ndc_near)
        else:
            t = depth
        out[i] = {
            "pixel": pixels.float(),
            "depth": depth.float(),
            "t": t.float(),
            "weight": weights[idx].float(),
            "error": error[idx].float(),
            "point": idx,
        }
    return out


class SparseDepthSampler:
    """``batch_size`` sparse-depth rays per step, uniform over all (training image, point) pairs.

    ``sample(step)`` -> dict(rays=Rays (N) through the exact projected pixel, depth=(N,), t=(N,),
    weight=(N,), image_index=(N,) int64, pixel=(N, 2) float). Stateless in (seed, step).
    """

    #: offset on the step seed so that sparse draws are independent of the RaySampler's for one seed.
    SEED_OFFSET = 7_777_777

    def __init__(self, scene: SceneData, batch_size: int, seed: int = 0):
        self.scene = scene
        self.batch_size = _check_positive_int("batch_size", batch_size)
        self.seed = int(seed)
        targets = sparse_depth_targets(scene)
        if targets is None:
            raise ConfigError("SparseDepthSampler: the scene has no sparse_points (run dofnerf-colmap first)")
        parts = [(i, t) for i, t in targets.items() if t["depth"].numel()]
        if not parts:
            raise ConfigError("SparseDepthSampler: no sparse point projects into a training view")
        self.image_index = torch.cat([torch.full((t["depth"].numel(),), i, dtype=torch.int64) for i, t in parts])
        self.targets = {k: torch.cat([t[k] for _, t in parts]) for k in ("pixel", "depth", "t", "weight")}
        self.num_targets = int(self.image_index.numel())

    def sample(self, step: int) -> dict:
        generator = step_generator(self.seed, step, offset=self.SEED_OFFSET)
        pick = torch.randint(self.num_targets, (self.batch_size,), generator=generator)
        ids = self.image_index[pick]
        pixels = self.targets["pixel"][pick]
        return {
            "rays": scene_rays(self.scene, ids, pixels),
            "depth": self.targets["depth"][pick],
            "t": self.targets["t"][pick],
            "weight": self.targets["weight"][pick],
            "image_index": ids,
            "pixel": pixels,
        }
