"""Stateless samplers: rays, patches on anchors, sparse depth; the DataModule."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dofnerf.data.datamodule import DofDataModule
from dofnerf.data.rays import image_rays, ndc_to_world
from dofnerf.data.samplers import (
    PatchSampler,
    RaySampler,
    SparseDepthSampler,
    anchor_positions,
    ds_nerf_weights,
    sparse_depth_targets,
    step_seed,
)
from dofnerf.data.scene import SceneData
from dofnerf.errors import ConfigError

H, W, F = 40, 50, 45.0


def _scene(n: int = 5, ndc: bool = True, sparse: bool = False) -> SceneData:
    g = torch.Generator().manual_seed(0)
    poses = torch.zeros(n, 3, 4)
    poses[:, :, :3] = torch.eye(3)
    poses[:, 0, 3] = torch.linspace(-0.2, 0.2, n)
    scene = SceneData(
        name="s", images=torch.rand(n, H, W, 3, generator=g), poses=poses, focal_px=F, height=H, width=W,
        near=1.3, far=8.0, train_ids=torch.tensor([i for i in range(n) if i % 4]),
        test_ids=torch.tensor([i for i in range(n) if i % 4 == 0]), kinds=["f11"] * n, ndc=ndc, ndc_near=1.0,
    )
    if sparse:
        m = 60
        z = torch.rand(m, generator=g) * 5 + 2
        xyz = torch.stack([(torch.rand(m, generator=g) - 0.5) * z, (torch.rand(m, generator=g) - 0.5) * z * 0.8, -z], 1)
        xyz[0, 2] = 5.0  # behind every camera: must be dropped
        error = torch.rand(m, generator=g) * 2
        scene.sparse_points = {"xyz": xyz, "error": error, "visibility": [torch.arange(m) for _ in range(n)]}
    return scene


def _assert_rays_equal(a, b):
    for name in ("origins", "directions", "viewdirs", "near", "far", "image_index"):
        torch.testing.assert_close(getattr(a, name), getattr(b, name))


def test_ray_sampler_is_a_function_of_seed_and_step():
    scene = _scene()
    a, b = RaySampler(scene, 256, seed=3), RaySampler(scene, 256, seed=3)
    x, y = a.sample(10), b.sample(10)  # a fresh ("resumed") sampler gives the same batch
    assert torch.equal(x["pixel"], y["pixel"]) and torch.equal(x["image_index"], y["image_index"])
    _assert_rays_equal(x["rays"], y["rays"])
    a.sample(11)
    assert torch.equal(a.sample(10)["pixel"], x["pixel"])  # order of calls does not matter
    assert not torch.equal(a.sample(11)["pixel"], x["pixel"])
    assert not torch.equal(RaySampler(scene, 256, seed=4).sample(10)["pixel"], x["pixel"])


def test_ray_sampler_restricted_to_images():
    """The joint phase draws rays of the in-focus images only: image_ids restricts the pool, still a
    function of (seed, step)."""
    scene = _scene(n=9)
    sampler = RaySampler(scene, 512, seed=0)
    subset = torch.tensor([2, 5])
    batch = sampler.sample(7, image_ids=subset)
    assert set(batch["image_index"].tolist()) == {2, 5}
    assert torch.equal(batch["pixel"], RaySampler(scene, 512, seed=0).sample(7, image_ids=subset)["pixel"])
    expected = scene.images[batch["image_index"], batch["pixel"][:, 1], batch["pixel"][:, 0]]
    torch.testing.assert_close(batch["rgb"], expected)
    with pytest.raises(ValueError, match="empty"):
        sampler.sample(7, image_ids=torch.tensor([], dtype=torch.int64))
    assert step_seed(3, 10) == 3 * 1_000_003 + 10


def test_ray_sampler_batch_contents():
    scene = _scene()
    batch = RaySampler(scene, 512, seed=0).sample(0)
    assert batch["rgb"].shape == (512, 3) and batch["pixel"].dtype == torch.int64
    assert batch["image_index"].dtype == torch.int64
    assert set(batch["image_index"].tolist()) <= set(scene.train_ids.tolist())
    x, y = batch["pixel"][:, 0], batch["pixel"][:, 1]
    torch.testing.assert_close(batch["rgb"], scene.images[batch["image_index"], y, x])
    full = image_rays(scene, int(batch["image_index"][0]))
    k = int(y[0]) * W + int(x[0])
    _assert_rays_equal(batch["rays"][0:1], full[k : k + 1])


def test_ray_table_gives_the_rays_built_per_batch(monkeypatch):
    """RAY_TABLE_MAX_RAYS: the precomputed table and the per-batch construction give the same rays, for
    every training image, a restricted pool, and a pool with a non-training image (built per batch)."""
    import dofnerf.data.samplers as samplers

    scene = _scene(n=9)
    tabled = RaySampler(scene, 512, seed=0)
    assert tabled.ray_table.table is not None and len(tabled.ray_table.table) == scene.train_ids.numel() * H * W
    monkeypatch.setattr(samplers, "RAY_TABLE_MAX_RAYS", 0)
    built = RaySampler(scene, 512, seed=0)
    assert built.ray_table.table is None
    for step, pool in ((3, None), (4, torch.tensor([2, 5])), (5, scene.test_ids[:1])):
        a, b = tabled.sample(step, image_ids=pool), built.sample(step, image_ids=pool)
        assert torch.equal(a["pixel"], b["pixel"]) and torch.equal(a["image_index"], b["image_index"])
        _assert_rays_equal(a["rays"], b["rays"])


def test_patch_sampler_gathers_its_patch_from_the_shared_ray_table(monkeypatch):
    """A patch's rays gathered from the ray table (shared with the ray sampler, as the data module does)
    are the rays built for the patch's pixels, row-major, for every patch of a joint phase's first steps."""
    import dofnerf.data.samplers as samplers

    scene = _scene(n=9)
    table = samplers.RayTable(scene)
    tabled = PatchSampler(scene, patch_size=8, anchor_stride=4, seed=0, ray_table=table)
    assert RaySampler(scene, 64, seed=0, ray_table=table).ray_table is tabled.ray_table
    monkeypatch.setattr(samplers, "RAY_TABLE_MAX_RAYS", 0)
    built = PatchSampler(scene, patch_size=8, anchor_stride=4, seed=0)
    assert built.ray_table.table is None
    for step in range(12):
        a, b = tabled.sample(step), built.sample(step)
        assert a["image_index"] == b["image_index"] and a["anchor"] == b["anchor"]
        _assert_rays_equal(a["rays"], b["rays"])
        y0, x0 = a["anchor"]
        full = image_rays(scene, a["image_index"])
        _assert_rays_equal(a["rays"][9:10], full[(y0 + 1) * W + x0 + 1 : (y0 + 1) * W + x0 + 2])


def test_ray_sampler_uniform_over_training_pixels():
    scene = _scene()
    sampler = RaySampler(scene, 4096, seed=1)
    ids = torch.cat([sampler.sample(s)["image_index"] for s in range(5)])
    counts = torch.bincount(ids, minlength=scene.num_images).float()
    assert counts[scene.test_ids].sum() == 0
    share = counts[scene.train_ids] / counts.sum()
    assert (share - 1 / 3).abs().max() < 0.02  # 3 training views, 20480 draws (sd ~ 0.0033)
    rows = torch.cat([sampler.sample(s)["pixel"][:, 1] for s in range(5)])
    assert abs(rows.float().mean().item() - (H - 1) / 2) < 0.5


def test_anchor_grid_topleft_and_center():
    assert anchor_positions(40, 16, 16, "topleft").tolist() == [0, 16, 24]  # 32 clamped to 40 - 16
    assert anchor_positions(40, 16, 15, "topleft").tolist() == [0, 15, 24]
    assert anchor_positions(40, 16, 16, "center").tolist() == [0, 16]  # centres 8, 24
    assert anchor_positions(44, 16, 16, "center").tolist() == [0, 16, 28]  # centre 40 clamped
    assert anchor_positions(48, 48, 16, "topleft").tolist() == [0]
    with pytest.raises(ConfigError, match="anchor_mode"):
        anchor_positions(40, 16, 16, "middle")


def test_patch_sampler_epochs_visit_every_pair_once_and_reshuffle():
    scene = _scene()
    sampler = PatchSampler(scene, patch_size=16, anchor_stride=16, seed=2)
    n = sampler.num_patches
    assert n == 3 * 3 * 4  # 3 train views x rows (0, 16, 24) x columns (0, 16, 32, 34)
    epoch0 = [sampler.pair(s) for s in range(n)]
    epoch1 = [sampler.pair(s) for s in range(n, 2 * n)]
    assert len(set(epoch0)) == n and set(epoch0) == set(epoch1) and epoch0 != epoch1
    fresh = PatchSampler(scene, patch_size=16, anchor_stride=16, seed=2)
    assert fresh.pair(n + 5) == epoch1[5]  # resumed mid-epoch: same patch
    for image, (y0, x0) in epoch0:
        assert image in scene.train_ids.tolist() and 0 <= y0 <= H - 16 and 0 <= x0 <= W - 16


def test_patch_batch_rays_row_major():
    scene = _scene()
    sampler = PatchSampler(scene, patch_size=8, anchor_stride=7, anchor_mode="center", seed=0)
    batch = sampler.sample(4)
    i, (y0, x0) = batch["image_index"], batch["anchor"]
    assert isinstance(i, int) and len(batch["rays"]) == 64 and batch["rgb"].shape == (8, 8, 3)
    torch.testing.assert_close(batch["rgb"], scene.images[i, y0 : y0 + 8, x0 : x0 + 8])
    full = image_rays(scene, i)
    rows = [(y0 + r) * W + x0 + c for r in range(8) for c in range(8)]
    _assert_rays_equal(batch["rays"], full[torch.tensor(rows)])


def test_patch_larger_than_image_is_config_error():
    with pytest.raises(ConfigError, match="patch_size=41"):
        PatchSampler(_scene(), patch_size=41)
    with pytest.raises(ConfigError, match="anchor_stride"):
        PatchSampler(_scene(), patch_size=8, anchor_stride=0)


@pytest.mark.parametrize("ndc", [True, False])
def test_sparse_depth_targets_lie_on_their_rays(ndc):
    scene = _scene(ndc=ndc, sparse=True)
    targets = sparse_depth_targets(scene)
    assert set(targets) == set(scene.train_ids.tolist())
    sampler = SparseDepthSampler(scene, 128, seed=0)
    batch = sampler.sample(3)
    assert torch.equal(SparseDepthSampler(scene, 128, seed=0).sample(3)["pixel"], batch["pixel"])
    rays = batch["rays"]
    point = rays.origins + batch["t"][:, None] * rays.directions
    if ndc:
        point = ndc_to_world(point.double(), H, W, F, scene.ndc_near).float()
    # every target point is one of the sparse points (the ray passes through it at t)
    diff = point.double()[:, None] - scene.sparse_points["xyz"].double()[None]
    dist = diff.norm(dim=-1).min(dim=1).values
    assert dist.max() < 1e-4
    for t in targets.values():
        assert 0 not in t["point"].tolist()  # the point behind the cameras was dropped
        assert (t["depth"] > 0).all()


def test_ds_nerf_weights_and_zero_error_guard():
    e = torch.tensor([0.0, 1.0, 2.0])
    torch.testing.assert_close(ds_nerf_weights(e), 2 * torch.exp(-(e / 1.0) ** 2))
    assert torch.isfinite(ds_nerf_weights(torch.zeros(4))).all()


def test_sparse_sampler_needs_points():
    assert sparse_depth_targets(_scene()) is None
    with pytest.raises(ConfigError, match="sparse_points"):
        SparseDepthSampler(_scene(), 8)


def test_datamodule_loaders():
    dm = DofDataModule(_scene(), batch_rays=64, patch_size=8, anchor_stride=8, seed=1)
    dm.setup("fit")
    assert dm.sparse_sampler is None and dm.ray_sampler.batch_size == 64
    it = iter(dm.train_dataloader())
    assert [next(it) for _ in range(3)] == [0, 1, 2]
    assert list(dm.val_dataloader()) == dm.scene.test_ids.tolist() == list(dm.test_dataloader())
    dm2 = DofDataModule(_scene(sparse=True), patch_size=8)
    dm2.setup()
    assert dm2.sparse_sampler is not None


def test_datamodule_loads_from_root(tmp_path, monkeypatch):
    from . import write_scene

    monkeypatch.setenv("DOFNERF_CACHE", str(tmp_path / "cache"))
    write_scene(tmp_path / "s", n=4)
    dm = DofDataModule(root=str(tmp_path / "s"), loader_kwargs={"holdout": 2}, patch_size=8)
    dm.setup()
    scene = dm.scene
    dm.setup()
    assert dm.scene is scene and np.array_equal(scene.test_ids.numpy(), [0, 2])
