"""The step plan: which batch a training step uses and how its random draws are seeded, both pure
functions of the global step (a run resumed from a checkpoint continues exactly where it stopped).

- pretrain phase (and the baseline method throughout): random rays of all training images;
- joint phase: one patch of one image (the patch sampler's choice for the joint step), except when
  that image is in focus: its scattered patch would equal the plain render, so the field trains on
  random rays of the in-focus images instead (``method.in_focus_images_as_rays``), and every
  ``method.in_focus_patch_every``-th such step the patch still gives the image's lens (only) a
  gradient, so an image can leave focus if its data says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch
from torch import Tensor

from dofnerf.dof.schedule import JOINT, joint_step

#: Step seeds: torch's RNG is re-seeded at every step from (seed, step) so that stochastic sampling
#: (stratified jitter, noise) is identical after a resume.
STEP_SEED_STRIDE = 1_000_003
#: Timing label of a joint step whose in-focus image trains on rays instead of its patch.
JOINT_RAYS = "joint_rays"


def step_seed(seed: int, step: int) -> int:
    """The seed of global ``step``'s random draws in a run with seed ``seed``."""
    return int(seed) * STEP_SEED_STRIDE + int(step)


def seed_step_rng(seed: int, device: torch.device) -> None:
    """Seed the global generators that a training step draws from (sample jitter, occupancy jitter):
    the CPU generator, and the current CUDA device's when training there, so a resumed run draws the
    same numbers. ``torch.manual_seed`` does the same but also queues a lazy seeding of every CUDA
    device with a captured stack trace, about 0.1 ms per call on a CPU run of a CUDA build."""
    torch.default_generator.manual_seed(seed)
    if device.type == "cuda":
        torch.cuda.manual_seed(seed)


def in_focus_images(train_ids: Tensor, max_radius_px: Tensor, image_index: int, threshold_px: float) -> Optional[Tensor]:
    """The (K,) in-focus training images whose random rays replace a joint step's patch of
    ``image_index``, or None when that image is not in focus.

    Args:
        train_ids: (N_train,) int64 training image indices.
        max_radius_px: (N,) each image's largest |defocus radius| over the scene's disparity range.
        image_index: the image the patch sampler drew.
        threshold_px: ``method.in_focus_radius_px``: an image whose largest radius is below it is in focus.
    """
    in_focus = train_ids[max_radius_px[train_ids] < float(threshold_px)]
    if not bool((in_focus == image_index).any()):
        return None
    return in_focus


@dataclass
class StepBatch:
    """What one training step trains on.

    Attributes:
        label: ``pretrain`` | ``joint`` (a patch, scattered) | ``joint_rays`` (an in-focus image's step
            on random rays of the in-focus images); timings are recorded under it.
        batch: the sampler's batch (``rays``, ``rgb`` and, for a patch, ``image_index``).
        lens_patch: on a ``joint_rays`` step, the drawn image's patch when it also gives the lens a
            gradient (every ``in_focus_patch_every``-th such step), else None.
    """

    label: str
    batch: dict
    lens_patch: Optional[dict] = None


def plan_step(step: int, phase: str, datamodule, *, pretrain_steps: int, in_focus_patch_every: int,
              in_focus_for) -> StepBatch:
    """The batch of global ``step`` in ``phase`` (see the module docstring).

    Args:
        datamodule: holds ``ray_sampler`` and ``patch_sampler`` (both sample by step).
        in_focus_for: ``image_index -> (K,) in-focus images or None`` (:func:`in_focus_images` with the
            module's current lens, or always None when in-focus images keep their patches).
    """
    if phase != JOINT:
        return StepBatch(phase, datamodule.ray_sampler.sample(step))
    js = joint_step(step, pretrain_steps)
    batch = datamodule.patch_sampler.sample(js)
    in_focus = in_focus_for(int(batch["image_index"]))
    if in_focus is None:
        return StepBatch(JOINT, batch)
    every = int(in_focus_patch_every)
    lens_patch = batch if every > 0 and js % every == 0 else None
    return StepBatch(JOINT_RAYS, datamodule.ray_sampler.sample(step, image_ids=in_focus), lens_patch)
