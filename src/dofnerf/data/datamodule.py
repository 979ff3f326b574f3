"""A light LightningDataModule over one scene.

The LightningModule samples its batches by global step (``datamodule.ray_sampler.sample(step)`` in
stage 1, ``datamodule.patch_sampler.sample(step - num_pretrain_steps)`` in stage 2), so the training
loader only yields an endless step counter; validation and test loaders yield one test image index
per batch.
"""

from __future__ import annotations

from typing import Any, Iterator, Mapping, Optional

import lightning as L
from torch.utils.data import DataLoader, IterableDataset

from dofnerf.data.llff import load_scene
from dofnerf.data.samplers import PatchSampler, RaySampler, RayTable, SparseDepthSampler
from dofnerf.data.scene import SceneData


class StepCounter(IterableDataset):
    """Endless ints start, start + 1, ... (the module ignores them and uses its global step)."""

    def __init__(self, start: int = 0):
        self.start = int(start)

    def __iter__(self) -> Iterator[int]:
        step = self.start
        while True:
            yield step
            step += 1


def _identity(item: Any) -> Any:
    return item


class DofDataModule(L.LightningDataModule):
    """Scene + samplers.

    Args:
        scene: a ready SceneData (then ``root``/``loader_kwargs`` are ignored).
        root: scene folder for :func:`dofnerf.data.llff.load_scene`; loader_kwargs: its keyword args.
        batch_rays: stage-1 rays per step. patch_size, anchor_stride, anchor_mode: stage-2 patches.
        sparse_batch_rays: sparse-depth rays per step (when the scene has sparse points).
        seed: sampler seed. num_pretrain_steps: length of stage 1 (exposed for the module).
    """

    def __init__(
        self,
        scene: Optional[SceneData] = None,
        *,
        root: Optional[str] = None,
        loader_kwargs: Optional[Mapping[str, Any]] = None,
        batch_rays: int = 1024,
        patch_size: int = 48,
        anchor_stride: int = 16,
        anchor_mode: str = "topleft",
        sparse_batch_rays: int = 512,
        seed: int = 0,
        num_pretrain_steps: int = 200_000,
    ):
        super().__init__()
        if scene is None and root is None:
            raise ValueError("DofDataModule needs a scene or a root folder")
        self._scene = scene
        self.root = root
        self.loader_kwargs = dict(loader_kwargs or {})
        self.batch_rays = batch_rays
        self.patch_size = patch_size
        self.anchor_stride = anchor_stride
        self.anchor_mode = anchor_mode
        self.sparse_batch_rays = sparse_batch_rays
        self.seed = seed
        self.num_pretrain_steps = num_pretrain_steps
        self.ray_sampler: Optional[RaySampler] = None
        self.patch_sampler: Optional[PatchSampler] = None
        self.sparse_sampler: Optional[SparseDepthSampler] = None

    @property
    def scene(self) -> SceneData:
        if self._scene is None:
            self.setup()
        return self._scene

    def setup(self, stage: Optional[str] = None) -> None:
        """Load the scene (once) and build the samplers."""
        if self._scene is None:
            self._scene = load_scene(self.root, **self.loader_kwargs)
        if self.ray_sampler is None:
            scene = self._scene
            table = RayTable(scene)  # every training ray, shared by both samplers
            self.ray_sampler = RaySampler(scene, self.batch_rays, self.seed, ray_table=table)
            self.patch_sampler = PatchSampler(scene, self.patch_size, self.anchor_stride, self.anchor_mode, self.seed,
                                              ray_table=table)
            self.sparse_sampler = (
                SparseDepthSampler(scene, self.sparse_batch_rays, self.seed) if scene.sparse_points else None
            )

    def _start_step(self) -> int:
        trainer = getattr(self, "trainer", None)
        return int(getattr(trainer, "global_step", 0) or 0) if trainer is not None else 0

    def train_dataloader(self) -> DataLoader:
        return DataLoader(StepCounter(self._start_step()), batch_size=None, collate_fn=_identity)

    def _ids_loader(self) -> DataLoader:
        ids = [int(i) for i in self.scene.test_ids.tolist()]
        return DataLoader(ids, batch_size=None, shuffle=False, collate_fn=_identity)

    def val_dataloader(self) -> DataLoader:
        return self._ids_loader()

    def test_dataloader(self) -> DataLoader:
        return self._ids_loader()
