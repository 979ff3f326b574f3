"""The example plugin's own tests: the whole backbone contract from dofnerf.testing, in four lines."""

import torch

from dofnerf.testing import BackboneContract
from dofnerf_example.model import TinyFieldBackbone

torch.set_num_threads(1)


class TestTinyFieldContract(BackboneContract):
    @staticmethod
    def make_backbone(scene_info):
        return TinyFieldBackbone(scene_info=scene_info, width=16, depth=2, xyz_freqs=3, n_samples=12)
