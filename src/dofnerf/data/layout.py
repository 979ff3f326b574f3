"""Facts of the on-disk scene layout, defined once: capture kinds, training mixes, file and folder names.

A scene folder (DoF-NeRF's real-world layout; ``factor`` 1 means ``images/``)::

    poses_bounds.npy                          LLFF poses and depth bounds (one row per pose)
    images_<factor>/{f11,f4_obj,f4_bak}/      the triplet layout: one image per pose and kind
    images_<factor>/                          the plain LLFF layout: one image per pose
    lens_truth.json                           ground-truth lens of every image (built-in scenes)
    depth/NNN.npy                             per-pose depth maps (built-in scenes)
    sparse_points.npz                         COLMAP-like sparse points (dofnerf-colmap, groundtruth)
"""

from __future__ import annotations

#: The all-in-focus capture (the evaluation target of test views).
KIND_ALL_IN_FOCUS = "f11"
#: The foreground-focused shallow-DoF capture.
KIND_FOREGROUND = "f4_obj"
#: The background-focused shallow-DoF capture.
KIND_BACKGROUND = "f4_bak"
#: Capture kinds of the triplet layout, in their canonical order.
KINDS = (KIND_ALL_IN_FOCUS, KIND_FOREGROUND, KIND_BACKGROUND)
#: ``data.train_mix``: which capture training views use; ``alternate`` is f4_bak for odd global
#: indices and f4_obj for even ones.
TRAIN_MIX_ALTERNATE = "alternate"
TRAIN_MIXES = (TRAIN_MIX_ALTERNATE, KIND_FOREGROUND, KIND_BACKGROUND, KIND_ALL_IN_FOCUS)
#: ``data.layout``: the triplet layout (one folder per kind) or the plain LLFF layout.
LAYOUTS = ("triplet", "llff")

POSES_BOUNDS_FILE = "poses_bounds.npy"
LENS_TRUTH_FILE = "lens_truth.json"
DEPTH_FOLDER = "depth"
SPARSE_POINTS_FILE = "sparse_points.npz"
#: The full-resolution image folder; ``images_<factor>`` holds a downsampled copy.
IMAGES_FOLDER = "images"


def image_folder_name(factor: int) -> str:
    """``images`` for factor 1, else ``images_<factor>``."""
    return IMAGES_FOLDER if factor == 1 else f"{IMAGES_FOLDER}_{factor}"


def training_kind(index: int, train_mix: str) -> str:
    """The capture kind a training view of global ``index`` trains on."""
    if train_mix == TRAIN_MIX_ALTERNATE:
        return KIND_BACKGROUND if index % 2 == 1 else KIND_FOREGROUND
    return train_mix


def known_sharp(kinds: list[str], layout: str, reference: dict) -> list[bool]:
    """Per image, whether the data itself declares it all-in-focus: in the triplet layout (and the
    built-in scenes, which are triplet folders) an image of the all-in-focus capture kind (f11, the
    small-aperture photo the held-out views are scored against); in the llff layout every photo when the
    photos are declared sharp (``data.photos_sharp=true``: the reference is the photos themselves and
    sharp). An llff photo is labelled f11 by default whatever its depth of field, so the label alone
    declares nothing there.

    Args:
        kinds: per image, its capture kind; layout: ``triplet`` or ``llff``; reference: the scene's
            ``extras["reference"]`` (``{"sharp": bool, "source": str}``).
    Returns:
        one bool per image.
    """
    if layout == "triplet":
        return [k == KIND_ALL_IN_FOCUS for k in kinds]
    photos_sharp = bool(reference.get("sharp")) and reference.get("source") == "photos"
    return [photos_sharp] * len(kinds)
