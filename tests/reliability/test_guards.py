"""The named numerical guards that no other test names: each on the hard case it guards.

(The guards of ops/, dof/ and the NeRF path are covered in tests/ops, tests/dof and
test_hard_cases.py; docs/reliability.md lists every guard with its test.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dofnerf.data import llff, sparse
from dofnerf.data.samplers import SPARSE_MIN_DEPTH, SPARSE_MIN_MEAN_ERROR, ds_nerf_weights, project_points
from dofnerf.data.scenes.geometry import PARALLEL_DENOM_EPS, RAY_T_MIN, Quad, Sphere, intersect_quad, intersect_sphere
from dofnerf.data.scenes.synthetic import DISPARITY_RANGE_MIN, normalised_disparity, synthetic_defocus
from dofnerf.errors import DataError
from dofnerf.ops.camera_paths import UNIT_NORM_MIN, look_at


def test_unit_norm_min_degenerate_look_at_is_finite():
    """look_at with target == centre (zero viewing vector): UNIT_NORM_MIN keeps 0 / 0 out (axes 0, no NaN)."""
    c = torch.tensor([0.0, 0.0, 1.0])
    pose = look_at(c, c.clone(), torch.tensor([0.0, 1.0, 0.0]))
    assert torch.isfinite(pose).all() and UNIT_NORM_MIN > 0


def test_sparse_min_mean_error_all_zero_errors():
    """Every reprojection error 0 (ground-truth points): the mean is floored, weights are 2, not NaN."""
    w = ds_nerf_weights(torch.zeros(5))
    torch.testing.assert_close(w, torch.full((5,), 2.0))
    assert SPARSE_MIN_MEAN_ERROR > 0


def test_sparse_min_depth_point_on_the_camera_plane():
    """A point at depth 0 (on the camera centre's plane) projects finitely and is then dropped by depth."""
    c2w = torch.eye(4, dtype=torch.float64)[:3]
    xyz = torch.tensor([[0.5, 0.0, 0.0], [0.0, 0.0, -2.0]], dtype=torch.float64)
    pixels, depth = project_points(c2w, xyz, 24, 32, 30.0)
    assert torch.isfinite(pixels).all()
    assert float(depth[0]) <= SPARSE_MIN_DEPTH < float(depth[1])


def test_min_valid_depth_projection_finite():
    c2w = np.eye(4)[:3]
    pixels, depth = sparse.project(c2w, np.array([[0.3, 0.2, 0.0]]), 24, 32, 30.0)
    assert np.isfinite(pixels).all() and depth[0] <= sparse.MIN_VALID_DEPTH


def test_disparity_range_min_constant_depth_image():
    """A flat depth map: (max - min) disparity is 0, the normalisation divides by DISPARITY_RANGE_MIN."""
    depth = torch.full((4, 5), 3.0)
    norm, lo, hi = normalised_disparity(depth)
    assert torch.equal(norm, torch.zeros_like(norm)) and lo == hi
    radius, k, focus = synthetic_defocus(depth, 0.1)
    assert torch.isfinite(radius).all() and math.isfinite(k) and k == pytest.approx(20.0 / DISPARITY_RANGE_MIN)


def test_parallel_denom_eps_and_ray_t_min():
    """A ray parallel to a quad (denominator 0) misses instead of dividing by 0; a ray starting on a
    surface (t = 0) does not hit it again (RAY_T_MIN)."""
    quad = Quad((-1.0, -1.0, -2.0), (2.0, 0.0, 0.0), (0.0, 2.0, 0.0), None)
    origins = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, -2.0]], dtype=torch.float64)
    directions = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]], dtype=torch.float64)
    t, hit, u, v = intersect_quad(quad, origins, directions)
    assert not bool(hit[0]) and math.isinf(float(t[0]))  # parallel
    assert not bool(hit[1])  # on the surface: t = 0 < RAY_T_MIN
    sphere = Sphere((0.0, 0.0, -3.0), 1.0)
    t_s, hit_s = intersect_sphere(sphere, torch.tensor([[0.0, 0.0, 0.0]], dtype=torch.float64),
                                  torch.tensor([[0.0, 0.0, -1.0]], dtype=torch.float64))
    assert bool(hit_s[0]) and float(t_s[0]) == pytest.approx(2.0)
    assert PARALLEL_DENOM_EPS > 0 and RAY_T_MIN > 0


def test_recenter_min_norm_cancelling_axes():
    """Two cameras looking in opposite directions: the mean viewing axis is 0 and cannot be normalised;
    a DataError says so instead of NaN poses."""
    a = np.eye(4)[:3]
    b = a.copy()
    b[:, 2] *= -1
    b[:, 0] *= -1
    with pytest.raises(DataError, match="cancel"):
        llff.average_pose(np.stack([a, b]))
