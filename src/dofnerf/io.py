"""File helpers shared by every writer: atomic writes and image I/O.

Every file the framework writes (checkpoints, metrics.json, generated scenes, reports) goes through
:func:`atomic_write` so that a kill during a write leaves the previous file intact: the bytes go to a
temporary file in the same folder, are flushed and fsynced, then renamed over the target.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator

import imageio.v3 as iio
import numpy as np

from dofnerf.errors import DataError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp", ".exr")


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``target``; on success rename it over ``target``.

    On an exception the temporary file is removed and ``target`` is untouched.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp" + target.suffix, dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write(target: str | os.PathLike, write: Callable[[Path], Any]) -> Path:
    """Call ``write(tmp_path)`` and atomically move the result to ``target``."""
    with atomic_path(target) as tmp:
        write(tmp)
    return Path(target)


def atomic_write_bytes(target: str | os.PathLike, data: bytes) -> Path:
    return atomic_write(target, lambda p: p.write_bytes(data))


def atomic_write_text(target: str | os.PathLike, text: str) -> Path:
    return atomic_write(target, lambda p: p.write_text(text, encoding="utf-8"))


def atomic_write_json(target: str | os.PathLike, obj: Any) -> Path:
    """Write JSON (NaN/inf are written as null so the file stays valid JSON)."""
    text = json.dumps(_finite_or_none(obj), indent=2, sort_keys=False)
    return atomic_write_text(target, text + "\n")


def _finite_or_none(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    if isinstance(obj, np.generic):
        return _finite_or_none(obj.item())
    return obj


def to_uint8(image: np.ndarray) -> np.ndarray:
    """float image in [0, 1] (any shape) -> uint8, rounded, clipped."""
    return (np.clip(np.asarray(image, dtype=np.float64), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def write_png(target: str | os.PathLike, image: np.ndarray) -> Path:
    """Atomically write an (H, W, 3) or (H, W) image (float in [0, 1] or uint8) as PNG.

    PNG metadata carries no timestamp, so the same pixels give byte-identical files.
    """
    array = image if np.asarray(image).dtype == np.uint8 else to_uint8(image)
    return atomic_write(target, lambda p: iio.imwrite(p, array, extension=".png"))


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as float32 (H, W, 3) in [0, 1]; raise DataError naming the file if unreadable."""
    path = Path(path)
    try:
        array = np.asarray(iio.imread(path))
    except Exception as exc:  # noqa: BLE001 - any decoder failure is a user-data problem
        raise DataError(f"{path}: cannot read image ({type(exc).__name__}: {exc}); expected a valid image file") from None
    if array.ndim == 2:
        array = np.repeat(array[..., None], 3, axis=-1)
    if array.ndim != 3 or array.shape[-1] not in (3, 4):
        raise DataError(f"{path}: image has shape {array.shape}; expected (H, W, 3) RGB or (H, W, 4) RGBA")
    array = array[..., :3]
    if np.issubdtype(array.dtype, np.integer):
        array = array.astype(np.float32) / float(np.iinfo(array.dtype).max)
    else:
        array = np.clip(array.astype(np.float32), 0.0, 1.0)
    return array


def list_images(folder: str | os.PathLike) -> list[Path]:
    """Image files in ``folder`` (common formats), sorted by name; hidden files skipped."""
    folder = Path(folder)
    return sorted(
        p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_SUFFIXES
    )
