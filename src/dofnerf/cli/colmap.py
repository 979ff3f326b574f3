"""``dofnerf-colmap``: poses for a custom scene, written as an LLFF scene folder ``out``.

Three entry points::

    dofnerf-colmap images=<folder of photos | video file> out=<new folder> [matcher=...] [frames=60]
    dofnerf-colmap model=<COLMAP sparse model folder> [images=<its image folder>] out=<new folder>
    dofnerf-colmap transforms=<transforms.json> out=<new folder> [near=<d> far=<d>]

The first runs structure from motion (:func:`dofnerf.data.colmap.run_colmap`); the others import
poses (:mod:`dofnerf.data.pose_import`). Each writes ``poses_bounds.npy`` (+ ``sparse_points.npz``
where there are point tracks) and ``out/images``. Progress goes to stderr; a user error prints one
line and exits with status 2; the input is only read.
"""

from __future__ import annotations

import argparse
import sys
from typing import Optional, Sequence

from dofnerf.data.colmap import run_colmap
from dofnerf.data.pose_import import import_colmap_model, import_transforms
from dofnerf.errors import USER_ERROR_EXIT_CODE, DofnerfError

def _bool(value: str) -> bool:
    lowered = str(value).lower()
    if lowered in ("true", "1", "yes"):
        return True
    if lowered in ("false", "0", "no"):
        return False
    raise ValueError(value)


_bool.__name__ = "bool"

KEYS = {
    "images": str,
    "out": str,
    "model": str,
    "transforms": str,
    "near": float,
    "far": float,
    "matcher": str,
    "camera_model": str,
    "camera_mode": str,
    "num_threads": int,
    "max_image_size": int,
    "max_num_features": int,
    "min_registered": int,
    "undistort": _bool,
    "frames": int,
    "seed": int,
}
USAGE = ("usage: dofnerf-colmap images=<folder|video> out=<dir> | model=<sparse model> [images=<dir>] out=<dir> | "
         "transforms=<transforms.json> out=<dir>")


def parse(argv: Sequence[str]) -> dict:
    """``key=value`` (or ``--key value`` / ``--key=value``) arguments -> kwargs; DofnerfError on bad keys."""
    parser = argparse.ArgumentParser(
        prog="dofnerf-colmap",
        description="Poses for your own scene: structure from motion (pycolmap) on photos or a video, or an import "
        "of a COLMAP model or a transforms.json, written as an LLFF scene folder.",
        epilog="examples: dofnerf-colmap images=photos/ out=scenes/mine | dofnerf-colmap images=walk.mp4 out=scenes/walk "
        "frames=40 | dofnerf-colmap model=colmap/sparse/0 images=photos/ out=scenes/mine | "
        "dofnerf-colmap transforms=transforms.json out=scenes/mine",
    )
    parser.add_argument("overrides", nargs="*", help="key=value with key in: " + ", ".join(KEYS))
    for key, kind in KEYS.items():
        parser.add_argument(f"--{key}", type=kind, default=None)
    parsed = parser.parse_args(list(argv))
    values = {k: v for k, v in vars(parsed).items() if k != "overrides" and v is not None}
    for item in parsed.overrides:
        key, sep, value = item.partition("=")
        if not sep or key not in KEYS:
            raise DofnerfError(f"argument {item!r}: expected key=value with key in {', '.join(KEYS)}")
        try:
            values[key] = KEYS[key](value)
        except ValueError:
            raise DofnerfError(f"{key}={value!r}: expected {KEYS[key].__name__}") from None
    if "out" not in values:
        raise DofnerfError(f"missing out=<dir>; {USAGE}")
    if "model" in values and "transforms" in values:
        raise DofnerfError(f"model= and transforms= are two entry points; give one. {USAGE}")
    if "model" not in values and "transforms" not in values and "images" not in values:
        raise DofnerfError(f"missing images=<folder|video> (or model= / transforms=); {USAGE}")
    return values


#: Keys each import entry point accepts (the rest are structure-from-motion options).
IMPORT_KEYS = {"model": ("model", "images", "out", "undistort"), "transforms": ("transforms", "out", "near", "far")}


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        kwargs = parse(argv)
        say = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
        for entry, allowed in IMPORT_KEYS.items():
            if entry in kwargs:
                extra = sorted(set(kwargs) - set(allowed))
                if extra:
                    raise DofnerfError(f"{', '.join(extra)}: not used with {entry}= (it accepts {', '.join(allowed)})")
        if "transforms" in kwargs:
            import_transforms(kwargs.pop("transforms"), kwargs.pop("out"), progress=say, **kwargs)
        elif "model" in kwargs:
            import_colmap_model(kwargs.pop("model"), kwargs.pop("out"), progress=say, **kwargs)
        else:
            images, out = kwargs.pop("images"), kwargs.pop("out")
            run_colmap(images, out, progress=say, **kwargs)
    except DofnerfError as exc:
        print(f"dofnerf-colmap: error: {exc}", file=sys.stderr)
        return USER_ERROR_EXIT_CODE
    return 0


if __name__ == "__main__":
    sys.exit(main())
