"""Camera paths for novel-view rendering (pure functions on (3, 4) camera-to-world poses, OpenGL axes)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

#: Smallest vector norm normalised by :func:`_unit`; guards a division by zero for degenerate input.
UNIT_NORM_MIN = 1e-12
#: Smallest spiral radius per axis (working units): guards a degenerate spiral (all cameras on one
#: point or one line) that would not move at all.
SPIRAL_MIN_RADIUS = 1e-3


def _unit(v: Tensor) -> Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(UNIT_NORM_MIN)


def look_at(centre: Tensor, target: Tensor, up: Tensor) -> Tensor:
    """Camera-to-world (3, 4) at ``centre`` looking at ``target`` (OpenGL: the camera looks down -z).

    Example: a camera at z = 1 looking at the origin has the identity rotation::

        >>> look_at(torch.tensor([0.0, 0.0, 1.0]), torch.zeros(3), torch.tensor([0.0, 1.0, 0.0]))
        tensor([[1., 0., 0., 0.],
                [0., 1., 0., 0.],
                [0., 0., 1., 1.]])
    """
    back = _unit(centre - target)
    right = _unit(torch.linalg.cross(up, back))
    true_up = torch.linalg.cross(back, right)
    return torch.stack([right, true_up, back, centre], dim=-1)


def mean_pose(poses: Tensor) -> Tensor:
    """Average camera (3, 4) of (N, 3, 4) poses: mean centre, mean axes re-orthonormalised.

    Example: two identity cameras 0.2 apart along x::

        >>> poses = torch.eye(3, 4).repeat(2, 1, 1)
        >>> poses[1, 0, 3] = 0.2
        >>> mean_pose(poses)[:, 3]
        tensor([0.1000, 0.0000, 0.0000])
    """
    centre = poses[:, :, 3].mean(0)
    back = _unit(poses[:, :, 2].mean(0))
    up = poses[:, :, 1].mean(0)
    right = _unit(torch.linalg.cross(up, back))
    true_up = torch.linalg.cross(back, right)
    return torch.stack([right, true_up, back, centre], dim=-1)


def spiral_path(poses: Tensor, focus_depth: float, frames: int, *, rotations: float = 2.0, radius_scale: float = 1.0) -> Tensor:
    """A spiral of ``frames`` poses around the mean camera, all looking at the point ``focus_depth``
    in front of it (LLFF's render path, in spirit).

    Args:
        poses: (N, 3, 4) training poses. focus_depth: distance to the look-at point (> 0).
    Returns:
        (frames, 3, 4).

    Example::

        >>> poses = torch.eye(3, 4).repeat(2, 1, 1)
        >>> poses[1, 0, 3] = 0.2
        >>> spiral_path(poses, focus_depth=4.0, frames=3).shape
        torch.Size([3, 3, 4])
    """
    if frames <= 0:
        raise ValueError(f"frames must be positive, got {frames}")
    avg = mean_pose(poses)
    offsets = poses[:, :, 3] - avg[:, 3]
    local = offsets @ avg[:, :3]  # (N, 3) in the mean camera's axes
    radii = torch.quantile(local.abs(), 0.9, dim=0).clamp_min(SPIRAL_MIN_RADIUS) * radius_scale
    target = avg[:, 3] - avg[:, 2] * focus_depth
    out = []
    for i in range(frames):
        theta = 2 * math.pi * rotations * i / frames
        shift = torch.tensor([math.cos(theta), -math.sin(theta), -math.sin(theta * 0.5)], dtype=poses.dtype) * radii
        centre = avg[:, 3] + avg[:, :3] @ shift
        out.append(look_at(centre, target, avg[:, 1]))
    return torch.stack(out)
