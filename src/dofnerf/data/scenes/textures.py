"""Textures for the built-in scenes: the photographs that scikit-image ships inside its wheel.

Only images stored in ``skimage/data`` itself are used (checked on scikit-image 0.26: every name in
:data:`TEXTURE_LOADERS` loads with no network access; ``skin``, ``lily``, ``kidney``, ``eagle``,
``vortex``, ``human_mitosis`` and ``protein_transport`` need a download and are not used).

Textures are decoded from sRGB to *linear* radiance here; every average the renderers take is in linear
radiance and only the final image is sRGB-encoded (:func:`linear_to_srgb`).
"""

from __future__ import annotations

import functools
from typing import Callable

import numpy as np
import torch

from dofnerf.errors import DataError

SRGB_LINEAR_THRESHOLD = 0.04045
"""sRGB-encoded value below which the sRGB transfer curve is linear (IEC 61966-2-1)."""
LINEAR_SRGB_THRESHOLD = 0.0031308
"""Linear value below which the inverse sRGB transfer curve is linear (IEC 61966-2-1)."""


def _gray_to_rgb(gray: np.ndarray, tint: tuple[float, float, float]) -> np.ndarray:
    """(H, W) uint8/bool -> (H, W, 3) float in [0, 1] (sRGB-encoded), multiplied by a colour tint."""
    g = gray.astype(np.float64)
    if gray.dtype != bool:
        g = g / 255.0
    return np.clip(g[..., None] * np.asarray(tint, dtype=np.float64), 0.0, 1.0)


def _rgb(array: np.ndarray) -> np.ndarray:
    return np.asarray(array[..., :3], dtype=np.float64) / 255.0


def _skimage(name: str) -> np.ndarray:
    import skimage.data as sd  # scikit-image loads in about a second; only scene generation needs it

    out = getattr(sd, name)()
    if isinstance(out, tuple):  # stereo_motorcycle -> (left, right, disparity)
        out = out[0]
    return np.asarray(out)


TEXTURE_LOADERS: dict[str, Callable[[], np.ndarray]] = {
    "astronaut": lambda: _rgb(_skimage("astronaut")),
    "coffee": lambda: _rgb(_skimage("coffee")),
    "chelsea": lambda: _rgb(_skimage("chelsea")),
    "rocket": lambda: _rgb(_skimage("rocket")),
    "hubble_deep_field": lambda: _rgb(_skimage("hubble_deep_field")),
    "colorwheel": lambda: _rgb(_skimage("colorwheel")),
    "immunohistochemistry": lambda: _rgb(_skimage("immunohistochemistry")),
    "retina": lambda: _rgb(_skimage("retina")),
    "motorcycle": lambda: _rgb(_skimage("stereo_motorcycle")),
    "brick": lambda: _gray_to_rgb(_skimage("brick"), (1.0, 0.72, 0.55)),
    "gravel": lambda: _gray_to_rgb(_skimage("gravel"), (0.95, 0.9, 0.8)),
    "grass": lambda: _gray_to_rgb(_skimage("grass"), (0.55, 0.9, 0.45)),
    "camera": lambda: _gray_to_rgb(_skimage("camera"), (1.0, 1.0, 1.0)),
    "coins": lambda: _gray_to_rgb(_skimage("coins"), (1.0, 0.9, 0.6)),
    "moon": lambda: _gray_to_rgb(_skimage("moon"), (0.9, 0.92, 1.0)),
}
"""Texture name -> loader returning (H, W, 3) float64 sRGB-encoded values in [0, 1]."""


def srgb_to_linear(encoded: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """sRGB-encoded values in [0, 1] -> linear radiance (same shape and type)."""
    lib = torch if isinstance(encoded, torch.Tensor) else np
    low = encoded / 12.92
    high = ((encoded + 0.055) / 1.055) ** 2.4
    return lib.where(encoded <= SRGB_LINEAR_THRESHOLD, low, high)


def linear_to_srgb(linear: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """Linear radiance (clipped to [0, 1]: sensor saturation) -> sRGB-encoded values in [0, 1]."""
    lib = torch if isinstance(linear, torch.Tensor) else np
    x = lib.clip(linear, 0.0, 1.0)
    low = x * 12.92
    high = 1.055 * x ** (1.0 / 2.4) - 0.055
    return lib.where(x <= LINEAR_SRGB_THRESHOLD, low, high)


@functools.lru_cache(maxsize=None)
def _linear_full(name: str) -> np.ndarray:
    if name not in TEXTURE_LOADERS:
        raise DataError(f"texture={name!r} is not a known texture; known: {', '.join(sorted(TEXTURE_LOADERS))}")
    encoded = TEXTURE_LOADERS[name]()
    out = srgb_to_linear(encoded).astype(np.float32)
    out.setflags(write=False)
    return out


def load_texture(name: str, *, max_width: int | None = None) -> np.ndarray:
    """Linear-radiance texture (H, W, 3) float32, optionally prefiltered down to ``max_width`` columns.

    Downsampling uses skimage's anti-aliased resize in *linear* radiance (an average of radiance, as a
    camera integrates it), so a texture minified onto a small card does not alias. Never upsampled.
    """
    full = _linear_full(name)
    if max_width is None or max_width >= full.shape[1]:
        return full
    if max_width < 1:
        raise DataError(f"max_width={max_width}: a texture needs at least one column")
    return _resized(name, int(max_width))


@functools.lru_cache(maxsize=64)
def _resized(name: str, width: int) -> np.ndarray:
    from skimage.transform import resize  # see _skimage

    full = _linear_full(name)
    height = max(1, int(round(full.shape[0] * width / full.shape[1])))
    out = resize(full, (height, width, 3), order=1, anti_aliasing=True, preserve_range=True).astype(np.float32)
    out.setflags(write=False)
    return out
