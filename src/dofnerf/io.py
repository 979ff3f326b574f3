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

from dofnerf.errors import DataError, DofnerfError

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


def read_user_json(path: str | os.PathLike, what: str, error: type[DofnerfError] = DataError, key: str = "") -> Any:
    """Parse a JSON file the user handed in; any failure is one ``error`` naming the file.

    ``what`` says what the file should hold (``"a transforms.json"``, ``"a camera path"``) and ends the
    message; ``key`` (a config key such as ``"camera_path"``) is named before the path when the file came
    from one. Unreadable files, non-UTF-8 bytes and invalid JSON (with line and column) are all reported
    this way, never as a traceback.
    """
    path = Path(path)
    where = f"{key}={path}" if key else str(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise error(f"{where}: cannot read ({exc.strerror or exc}); expected {what}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{where}: not UTF-8 text ({exc.reason}); expected {what}") from None
    except json.JSONDecodeError as exc:
        raise error(f"{where}: invalid JSON at line {exc.lineno} column {exc.colno} ({exc.msg}); expected {what}") from None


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


#: PLY property types and their numpy dtypes (the names of the PLY 1.0 spec and their aliases).
PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def write_ply(target: str | os.PathLike, xyz: np.ndarray, rgb: np.ndarray | None = None) -> Path:
    """Atomically write a binary little-endian PLY point cloud: (M, 3) float positions and optional
    (M, 3) colours (float in [0, 1] or uint8)."""
    xyz = np.asarray(xyz, dtype="<f4").reshape(-1, 3)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if rgb is not None:
        colour = np.asarray(rgb)
        colour = colour if colour.dtype == np.uint8 else to_uint8(colour)
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    records = np.empty(xyz.shape[0], dtype=fields)
    records["x"], records["y"], records["z"] = xyz.T
    if rgb is not None:
        records["red"], records["green"], records["blue"] = colour.reshape(-1, 3).T
    props = "".join(f"property {'float' if t == '<f4' else 'uchar'} {n}\n" for n, t in fields)
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {xyz.shape[0]}\n{props}end_header\n"
    return atomic_write_bytes(target, header.encode("ascii") + records.tobytes())


def read_ply(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The vertices of a PLY file (ascii or binary, vertex element first): ``xyz`` (M, 3) float64 and,
    when present, ``rgb`` (M, 3) uint8. DataError naming the file when it is not such a PLY."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror}); expected a PLY point cloud") from None
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise DataError(f"{path}: not a PLY file (no 'ply' magic / end_header)")
    header = raw[:end].decode("ascii", errors="replace").splitlines()
    body = raw[raw.index(b"\n", end) + 1:]
    fmt, count, props, element = None, None, [], None
    for line in header:
        words = line.split()
        if not words:
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            element = words[1]
            if element == "vertex":
                count = int(words[2])
        elif words[0] == "property" and element == "vertex":
            if words[1] == "list" or words[1] not in PLY_TYPES:
                raise DataError(f"{path}: vertex property {' '.join(words[1:])!r} is not supported")
            props.append((words[2], PLY_TYPES[words[1]]))
    names = [n for n, _ in props]
    if count is None or not {"x", "y", "z"} <= set(names):
        raise DataError(f"{path}: no vertex element with x, y, z properties")
    try:
        if fmt == "ascii":
            table = np.loadtxt(body.decode("ascii").splitlines()[:count], ndmin=2) if count else np.zeros((0, len(props)))
            columns = {n: table[:, i] for i, n in enumerate(names)}
        elif fmt in ("binary_little_endian", "binary_big_endian"):
            order = "<" if fmt == "binary_little_endian" else ">"
            dtype = np.dtype([(n, order + t) for n, t in props])
            records = np.frombuffer(body, dtype=dtype, count=count)
            columns = {n: records[n] for n in names}
        else:
            raise DataError(f"{path}: PLY format {fmt!r}; expected ascii or binary")
    except (ValueError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: truncated or malformed PLY vertex data ({exc})") from None
    out = {"xyz": np.stack([columns[k] for k in ("x", "y", "z")], axis=1).astype(np.float64)}
    if {"red", "green", "blue"} <= set(names):
        out["rgb"] = np.stack([columns[k] for k in ("red", "green", "blue")], axis=1).astype(np.uint8)
    return out
