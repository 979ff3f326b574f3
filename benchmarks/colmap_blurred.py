"""Structure from motion on shallow-DoF photos: how many of a built-in scene's blurred renders register
and how far the recovered camera centres are from the truth (after a similarity alignment).

    python -m benchmarks.colmap_blurred --scene cards --width 256 --height 192 --views 24 --threads 2
    python -m benchmarks.colmap_blurred --scene-dir /tmp/cards   # an already generated scene
    python -m benchmarks.colmap_blurred --video                  # the same renders as an mp4 first

The photos are the scene's shallow-DoF renders as a training run sees them (``alternate``: f4_bak for
odd indices, f4_obj for even ones), copied into a plain folder without poses; ``dofnerf-colmap``'s
pipeline (:func:`dofnerf.data.colmap.run_colmap`) reconstructs them. Printed: registered / total,
the largest and mean centre error as a fraction of the camera spread (mean distance of the true
centres from their mean), the focal length error, and the wall time.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from dofnerf.data.colmap import run_colmap, umeyama
from dofnerf.data.layout import training_kind
from dofnerf.data.llff_format import decode_poses_bounds
from dofnerf.io import list_images, read_image


def blurred_photos(scene: Path, target: Path, mix: str) -> list[str]:
    """Copy each pose's shallow-DoF image (``mix``) into ``target``; returns the names in pose order."""
    target.mkdir(parents=True)
    names = []
    count = len(list_images(scene / "images" / "f11"))
    for i in range(count):
        kind = training_kind(i, mix)
        source = list_images(scene / "images" / kind)[i]
        name = f"{i:03d}{source.suffix}"
        shutil.copy(source, target / name)
        names.append(name)
    return names


def centre_errors(estimated: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, float]:
    """Per-camera centre error after the best similarity alignment, and the camera spread.

    Args:
        estimated, truth: (N, 3) centres of the same cameras.
    """
    s, rot, t = umeyama(estimated, truth)
    aligned = s * estimated @ rot.T + t
    spread = float(np.linalg.norm(truth - truth.mean(0), axis=1).mean())
    return np.linalg.norm(aligned - truth, axis=1), spread


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="cards")
    parser.add_argument("--scene-dir", default=None, help="an already generated scene (else one is generated)")
    parser.add_argument("--width", type=int, default=256)
    parser.add_argument("--height", type=int, default=192)
    parser.add_argument("--views", type=int, default=24)
    parser.add_argument("--mix", default="alternate",
                        help="which images: alternate | f4_obj | f4_bak (shallow DoF) | f11 (the sharp renders, for comparison)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--video", action="store_true", help="encode the photos as an mp4 and reconstruct that")
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="colmap-blurred-"))
    if args.scene_dir:
        scene = Path(args.scene_dir)
    else:
        from dofnerf.data.scenes.generate import generate_scene

        scene = Path(generate_scene(args.scene, work / "scene", width=args.width, height=args.height,
                                    num_views=args.views))
    truth, hwf, _ = decode_poses_bounds(np.load(scene / "poses_bounds.npy"))
    names = blurred_photos(scene, work / "photos", args.mix)
    source: Path = work / "photos"
    if args.video:
        import imageio.v3 as iio

        frames = np.stack([(read_image(work / "photos" / n) * 255).round().astype(np.uint8) for n in names])
        source = work / "walk.mp4"
        iio.imwrite(source, frames, extension=".mp4", fps=10, codec="libx264")
    start = time.perf_counter()
    result = run_colmap(source, work / "sfm", num_threads=args.threads, frames=len(names), progress=print,
                        min_registered=3)
    seconds = time.perf_counter() - start
    est, est_hwf, _ = decode_poses_bounds(np.load(result.poses_bounds_path))
    if args.video:  # frame_NNNNN.png: the frame index is the pose index
        index = [int(Path(n).stem.split("_")[1]) for n in result.image_names]
    else:
        index = [names.index(n) for n in result.image_names]
    errors, spread = centre_errors(est[:, :, 3], truth[index, :, 3])
    figures = {
        "scene": args.scene if not args.scene_dir else str(scene), "size": f"{int(hwf[0, 1])}x{int(hwf[0, 0])}",
        "input": "mp4" if args.video else "images", "mix": args.mix,
        "registered": len(result.image_names), "total": len(names),
        "centre_error_max_of_spread": float(errors.max() / spread),
        "centre_error_mean_of_spread": float(errors.mean() / spread),
        "focal_error": float(abs(np.median(est_hwf[:, 2]) - hwf[0, 2]) / hwf[0, 2]),
        "points": result.num_points, "reprojection_px": result.mean_reprojection_error_px,
        "seconds": seconds, "threads": args.threads,
    }
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
