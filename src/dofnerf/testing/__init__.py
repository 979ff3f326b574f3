"""Contract test kit for backbones (built-in and plugins): see :mod:`dofnerf.testing.contract`.

Use either the single call ``check_backbone(factory)`` or the pytest mix-in::

    from dofnerf.testing import BackboneContract

    class TestMyBackbone(BackboneContract):
        @staticmethod
        def make_backbone(scene_info):
            return MyBackbone(scene_info=scene_info, width=16)
"""

from dofnerf.testing.contract import (
    DEFAULT_SCENE,
    BackboneContract,
    check_backbone,
    check_eval_determinism,
    check_inference_render,
    check_forward,
    check_gradients,
    check_output,
    check_param_groups,
    check_training_step,
    make_camera_rays,
    make_random_rays,
    synthetic_batch_entry,
    target_colours,
)

__all__ = [
    "DEFAULT_SCENE",
    "BackboneContract",
    "check_backbone",
    "check_eval_determinism",
    "check_inference_render",
    "check_forward",
    "check_gradients",
    "check_output",
    "check_param_groups",
    "check_training_step",
    "make_camera_rays",
    "make_random_rays",
    "synthetic_batch_entry",
    "target_colours",
]
