"""``dofnerf-colmap images=<dir> out=<dir> [matcher=exhaustive|sequential] ...``: SfM for a custom scene.

Runs :func:`dofnerf.data.colmap.run_colmap` and writes ``poses_bounds.npy`` and ``sparse_points.npz``
into ``out`` (plus ``out/images`` as a copy of a plain image folder). Progress goes to stderr; a user
error prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
from typing import Optional, Sequence

from dofnerf.data.colmap import run_colmap
from dofnerf.errors import USER_ERROR_EXIT_CODE, DofnerfError

KEYS = {
    "images": str,
    "out": str,
    "matcher": str,
    "camera_model": str,
    "num_threads": int,
    "max_image_size": int,
    "max_num_features": int,
    "seed": int,
}


def parse(argv: Sequence[str]) -> dict:
    """``key=value`` (or ``--key value`` / ``--key=value``) arguments -> kwargs; DofnerfError on bad keys."""
    parser = argparse.ArgumentParser(
        prog="dofnerf-colmap",
        description="Structure from motion (pycolmap) for a folder of images or a triplet scene's f11 images.",
        epilog="example: dofnerf-colmap images=photos/ out=scenes/mine matcher=sequential",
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
    for required in ("images", "out"):
        if required not in values:
            raise DofnerfError(f"missing {required}=<dir>; usage: dofnerf-colmap images=<dir> out=<dir> [matcher=...]")
    return values


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        kwargs = parse(argv)
        images, out = kwargs.pop("images"), kwargs.pop("out")
        run_colmap(images, out, progress=lambda m: print(m, file=sys.stderr, flush=True), **kwargs)
    except DofnerfError as exc:
        print(f"dofnerf-colmap: error: {exc}", file=sys.stderr)
        return USER_ERROR_EXIT_CODE
    return 0


if __name__ == "__main__":
    sys.exit(main())
