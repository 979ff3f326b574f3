"""``python -m dofnerf.cli.sparse <scene_dir> [--count N]``: ground-truth sparse points for DS-NeRF.

Writes ``<scene_dir>/sparse_points.npz`` (or ``--out``) atomically from the scene's depth maps
(:func:`dofnerf.data.sparse.sparse_points_from_arrays`). A user error prints one ``error: ...`` line and
exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional, Sequence

from dofnerf.data.layout import SPARSE_POINTS_FILE
from dofnerf.data.sparse import (
    DEFAULT_COUNT,
    read_scene_depth,
    sparse_points_from_arrays,
    training_views,
    write_sparse_points,
)
from dofnerf.errors import USER_ERROR_EXIT_CODE, DataError


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m dofnerf.cli.sparse",
        description="Write sparse_points.npz (DS-NeRF's sparse depth) from a scene's ground-truth depth maps.",
    )
    parser.add_argument("scene_dir", help="scene folder with poses_bounds.npy and depth/NNN.npy")
    parser.add_argument("--count", type=int, default=DEFAULT_COUNT, help="number of points (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--holdout", type=int, default=8, help="sample only training views (i %% holdout != 0)")
    parser.add_argument("--out", default=None, help=f"output file (default <scene_dir>/{SPARSE_POINTS_FILE})")
    args = parser.parse_args(argv)
    try:
        c2w, depth_maps, focal_px = read_scene_depth(args.scene_dir)
        views = training_views(c2w.shape[0], args.holdout)
        points = sparse_points_from_arrays(c2w, depth_maps, focal_px, count=args.count, seed=args.seed, views=views)
        out = Path(args.out) if args.out else Path(args.scene_dir) / SPARSE_POINTS_FILE
        write_sparse_points(out, points)
    except DataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return USER_ERROR_EXIT_CODE
    per_point = len(points["vis_point"]) / max(1, len(points["xyz"]))
    print(f"wrote {out}: {len(points['xyz'])} points, {per_point:.2f} views per point")
    return 0


if __name__ == "__main__":
    sys.exit(main())
