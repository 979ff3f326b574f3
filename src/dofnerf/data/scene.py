"""The in-memory scene that the data layer hands to training.

Everything is in the scene's *working units*: the loader rescales the dataset (LLFF: by
``1 / (bd_factor * min near bound)``) and recentres the poses; ``scale`` converts back, so learned
focus distances and disparities can be reported in the dataset's own units:

    length_dataset = length_working / scale,  disparity_dataset = disparity_working * scale,
    K_dataset (pixels per unit dataset disparity) = K_working / scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import torch
from torch import Tensor

from dofnerf.api import SceneInfo


@dataclass
class LensTruth:
    """Ground-truth lens of one image, in the dataset's own units (None fields: unknown).

    Attributes:
        K_px_per_disparity: signed-radius slope K in pixels per unit of dataset inverse depth
            (thin lens: focal_px * aperture_diameter / 2).
        focus_disparity: 1 / focus distance, dataset units.
        kind: which capture this image is (``f11`` all-in-focus, ``f4_obj`` foreground-focused,
            ``f4_bak`` background-focused).
    """

    K_px_per_disparity: Optional[float]
    focus_disparity: Optional[float]
    kind: str


@dataclass
class SceneData:
    """A loaded scene.

    Attributes:
        name: scene name (folder name or built-in scene name).
        images: (N, H, W, 3) float32 in [0, 1]: the image each view is *trained* on (its training
            kind, for example f4_bak / f4_obj alternating) for training views, and the evaluation
            target (all-in-focus, f11) for test views.
        poses: (N, 3, 4) camera-to-world, OpenGL axes [right, up, backwards], working units.
        focal_px: focal length in pixels (at the loaded resolution).
        height, width: image size in pixels.
        near, far: scene depth bounds in working units (min / max over images).
        train_ids, test_ids: (N_train,), (N_test,) int64 global image indices.
        kinds: per image, the capture kind the image in ``images`` is (``f11``, ``f4_obj``, ``f4_bak``).
        ndc: whether rays are generated in NDC (forward-facing scenes).
        ndc_near: NDC near plane in working units (1.0 for LLFF after rescaling).
        scale: working units per dataset unit (see module docstring).
        lens_truth: per-image ground truth where the dataset has it (built-in scenes do), else None.
        aif_images: optional (N, H, W, 3) all-in-focus image of every view (for diagnostics, and the
            "train on all-in-focus" bound); None where the dataset has no f11.
        sparse_points: optional dict for depth-supervised backbones: ``xyz`` (M, 3) working units,
            ``error`` (M,) reprojection error in pixels, ``visibility`` list of per-image index arrays.
        root: the folder the scene was loaded from.
    """

    name: str
    images: Tensor
    poses: Tensor
    focal_px: float
    height: int
    width: int
    near: float
    far: float
    train_ids: Tensor
    test_ids: Tensor
    kinds: list[str]
    ndc: bool = True
    ndc_near: float = 1.0
    scale: float = 1.0
    lens_truth: Optional[list[LensTruth]] = None
    aif_images: Optional[Tensor] = None
    sparse_points: Optional[dict] = None
    root: Optional[str] = None
    extras: dict = field(default_factory=dict)

    @property
    def num_images(self) -> int:
        return int(self.images.shape[0])

    def intrinsics(self) -> Tensor:
        """(3, 3) pinhole intrinsics in pixels (principal point at the image centre)."""
        return torch.tensor(
            [[self.focal_px, 0.0, self.width / 2.0], [0.0, self.focal_px, self.height / 2.0], [0, 0, 1.0]]
        )


def scene_info_for(scene: SceneData) -> SceneInfo:
    """The :class:`~dofnerf.api.SceneInfo` a backbone is built with: NDC bounds and box for an NDC
    scene, else the scene's near / far and a box around the cameras that reaches ``far`` beyond them."""
    if scene.ndc:
        near, far = 0.0, 1.0
        bbox = ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    else:
        near, far = float(scene.near), float(scene.far)
        centres = scene.poses[:, :, 3]
        lo = (centres.min(0).values - far).tolist()
        hi = (centres.max(0).values + far).tolist()
        bbox = (tuple(lo), tuple(hi))
    return SceneInfo(
        ndc=bool(scene.ndc), near=near, far=far, ndc_near=float(scene.ndc_near), scene_bbox=bbox,
        num_images=scene.num_images,
    )
