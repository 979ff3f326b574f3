"""Writing a scene's images: linear radiance -> sRGB PNG, with the box-averaged ``images_<factor>`` copy.

Shared by the thin-lens generator (:mod:`.generate`) and the synthetic protocol (:mod:`.synthetic`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import torch

from dofnerf.data.layout import IMAGES_FOLDER, image_folder_name
from dofnerf.data.scenes.textures import linear_to_srgb
from dofnerf.io import to_uint8, write_png


def downsample_linear(linear: torch.Tensor, factor: int) -> torch.Tensor:
    """(H, W, 3) -> (H/f, W/f, 3) box average (an exact lower-resolution sensor)."""
    h, w, _ = linear.shape
    return linear.reshape(h // factor, factor, w // factor, factor, 3).mean(dim=(1, 3))


def write_scene_image(out_dir: Path, kind: str, index: int, linear: torch.Tensor, factor: Optional[int],
                      name: Optional[str] = None) -> None:
    """sRGB-encode and write ``images/<kind>/<name>.png`` (name: NNN) and the ``images_<factor>`` copy."""
    stem = f"{index:03d}" if name is None else name
    write_png(out_dir / IMAGES_FOLDER / kind / f"{stem}.png", to_uint8(linear_to_srgb(linear.double()).numpy()))
    if factor is not None and factor > 1:
        small = downsample_linear(linear.double(), factor)
        write_png(out_dir / image_folder_name(factor) / kind / f"{stem}.png", to_uint8(linear_to_srgb(small).numpy()))
