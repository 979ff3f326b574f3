"""Camera rays and the NDC warp against float64 references."""

from __future__ import annotations

import math

import torch

from dofnerf.data.rays import (
    NDC_MIN_ABS_DIR_Z,
    VIEWDIR_MIN_NORM,
    camera_directions,
    grid_pixels,
    image_rays,
    make_rays,
    ndc_rays,
    ndc_to_world,
    pose_rays,
    unit,
    world_rays,
    world_z_to_ndc_t,
)
from dofnerf.data.samplers import project_points
from dofnerf.data.scene import SceneData

H, W, FOCAL, NEAR = 30, 40, 35.0, 1.0


def _random_rotation(generator: torch.Generator, scale: float = 0.2) -> torch.Tensor:
    a = torch.randn(3, 3, generator=generator, dtype=torch.float64) * scale
    return torch.linalg.matrix_exp(a - a.T)  # small rotation near identity (forward-facing)


def _forward_rays(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    pixels = torch.rand(n, 2, generator=g, dtype=torch.float64) * torch.tensor([W, H], dtype=torch.float64)
    c2w = torch.cat([_random_rotation(g), torch.randn(3, 1, generator=g, dtype=torch.float64) * 0.3], dim=1)
    return world_rays(c2w, camera_directions(pixels, H, W, FOCAL))


def test_ndc_point_maps_back_to_original_ray_float64():
    origins, directions = _forward_rays(200)
    o_ndc, d_ndc = ndc_rays(origins, directions, H, W, FOCAL, NEAR)
    t = torch.rand(200, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(3)) * 0.98
    world = ndc_to_world(o_ndc + t * d_ndc, H, W, FOCAL, NEAR)
    # the recovered point lies on the original ray: (p - o) parallel to d, in front of the origin
    rel = world - origins
    cross = torch.linalg.cross(rel, directions)
    assert cross.norm(dim=-1).max() < 1e-9 * rel.norm(dim=-1).max().clamp_min(1.0)
    assert ((rel * directions).sum(-1) > 0).all()
    # and sits at world depth z = -n / (1 - t): disparity (1 - t) / n is linear in t
    torch.testing.assert_close(world[:, 2], -NEAR / (1.0 - t[:, 0]), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(world_z_to_ndc_t(world[:, 2], NEAR), t[:, 0], rtol=1e-10, atol=1e-12)


def test_ndc_t0_is_near_plane_and_t1_is_infinity():
    origins, directions = _forward_rays(50, seed=1)
    o_ndc, d_ndc = ndc_rays(origins, directions, H, W, FOCAL, NEAR)
    torch.testing.assert_close(o_ndc[:, 2], torch.full((50,), -1.0, dtype=torch.float64))
    torch.testing.assert_close((o_ndc + d_ndc)[:, 2], torch.ones(50, dtype=torch.float64))
    near_pts = ndc_to_world(o_ndc, H, W, FOCAL, NEAR)
    torch.testing.assert_close(near_pts[:, 2], torch.full((50,), -NEAR, dtype=torch.float64))


def test_ndc_guard_on_ray_parallel_to_image_plane():
    origins = torch.zeros(1, 3, dtype=torch.float64)
    directions = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64)
    o_ndc, d_ndc = ndc_rays(origins, directions, H, W, FOCAL, NEAR)
    assert torch.isfinite(o_ndc).all() and torch.isfinite(d_ndc).all()
    assert NDC_MIN_ABS_DIR_Z > 0


def test_projection_inverts_camera_directions():
    g = torch.Generator().manual_seed(5)
    c2w = torch.cat([_random_rotation(g), torch.randn(3, 1, generator=g, dtype=torch.float64)], dim=1)
    pixels = torch.rand(64, 2, generator=g, dtype=torch.float64) * torch.tensor([W, H], dtype=torch.float64)
    origins, directions = world_rays(c2w, camera_directions(pixels, H, W, FOCAL))
    depth = torch.rand(64, generator=g, dtype=torch.float64) * 5 + 1
    points = origins + depth[:, None] * directions  # cam z of directions is -1: depth = camera depth
    back, z = project_points(c2w, points, H, W, FOCAL)
    torch.testing.assert_close(back, pixels)
    torch.testing.assert_close(z, depth)


def _scene(ndc: bool) -> SceneData:
    g = torch.Generator().manual_seed(7)
    poses = torch.stack(
        [torch.cat([_random_rotation(g), torch.randn(3, 1, generator=g, dtype=torch.float64) * 0.2], 1) for _ in range(3)]
    ).float()
    return SceneData(
        name="t", images=torch.rand(3, H, W, 3), poses=poses, focal_px=FOCAL, height=H, width=W,
        near=1.5, far=9.0, train_ids=torch.tensor([1, 2]), test_ids=torch.tensor([0]), kinds=["f11"] * 3,
        ndc=ndc, ndc_near=NEAR,
    )


def test_image_rays_row_major_and_viewdirs():
    for ndc in (True, False):
        scene = _scene(ndc)
        rays = image_rays(scene, 2)
        assert len(rays) == H * W and rays.ndc == ndc and rays.ndc_near == NEAR
        assert (rays.image_index == 2).all()
        k = 7 * W + 11  # pixel (x=11, y=7)
        cam = camera_directions(torch.tensor([[11, 7]]), H, W, FOCAL)
        _, d = world_rays(scene.poses[2], cam)
        torch.testing.assert_close(rays.viewdirs[k], unit(d)[0])
        torch.testing.assert_close(rays.viewdirs.norm(dim=-1), torch.ones(H * W))
        if ndc:
            assert (rays.near == 0).all() and (rays.far == 1).all()
        else:
            assert (rays.near == 1.5).all() and (rays.far == 9.0).all()
            torch.testing.assert_close(rays.directions[k], d[0])
            torch.testing.assert_close(rays.origins[k], scene.poses[2, :, 3])


def test_pose_rays_match_image_rays_for_a_training_pose():
    scene = _scene(True)
    a = image_rays(scene, 1)
    b = pose_rays(scene.poses[1], H, W, FOCAL, scene, image_index=1)
    for name in ("origins", "directions", "viewdirs", "near", "far", "image_index"):
        torch.testing.assert_close(getattr(a, name), getattr(b, name))
    assert (pose_rays(scene.poses[1], H, W, FOCAL, scene).image_index == -1).all()


def test_grid_pixels_order():
    px = grid_pixels(2, 3)
    assert px.tolist() == [[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]]


def test_unit_guard_on_zero_vector():
    v = unit(torch.zeros(2, 3))
    assert torch.isfinite(v).all() and VIEWDIR_MIN_NORM > 0


def test_make_rays_float64_stays_float64():
    scene = _scene(True)
    rays = make_rays(
        scene.poses[:1].double().expand(4, 3, 4), torch.zeros(4, 2, dtype=torch.int64), torch.zeros(4, dtype=torch.int64),
        height=H, width=W, focal_px=FOCAL, ndc=True, ndc_near=NEAR, near=0.0, far=1.0,
    )
    assert rays.origins.dtype == torch.float64 and math.isclose(rays.ndc_near, NEAR)


def test_rays_go_through_pixel_centres():
    # continuous image point (W/2, H/2) is the principal point: index coordinate W/2 - 0.5
    axis = camera_directions(torch.tensor([[W / 2 - 0.5, H / 2 - 0.5]], dtype=torch.float64), H, W, FOCAL)
    torch.testing.assert_close(axis, torch.tensor([[0.0, 0.0, -1.0]], dtype=torch.float64))
    corner = camera_directions(torch.tensor([[0, 0]]), H, W, FOCAL)  # top-left pixel: left and up
    torch.testing.assert_close(corner, torch.tensor([[(0.5 - W / 2) / FOCAL, (H / 2 - 0.5) / FOCAL, -1.0]]))
