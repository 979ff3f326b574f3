"""Frames from a video for structure from motion: ``count`` frames, the sharpest of each window.

The video's frames are split into ``count`` equal consecutive windows; from each the frame with the
highest variance of the Laplacian (of its grey levels) is kept: motion blur and defocus lower it. The
video is read twice (scores, then the chosen frames) so that only one frame is in memory at a time.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Callable, Iterator, Optional

import numpy as np

from dofnerf.errors import DataError
from dofnerf.io import write_png

#: Fewest frames sampled from a video (structure from motion needs several views).
MIN_VIDEO_FRAMES = 3
#: ITU-R BT.601 luma weights: the grey level the sharpness score is computed on.
LUMA_WEIGHTS = (0.299, 0.587, 0.114)


def grey(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) in any numeric range -> (H, W) float64 luma."""
    return np.asarray(image, dtype=np.float64)[..., :3] @ np.asarray(LUMA_WEIGHTS)


def laplacian_variance(gray: np.ndarray) -> float:
    """Variance of the 4-neighbour Laplacian over the interior pixels of an (H, W) image (>= 3 x 3)."""
    g = np.asarray(gray, dtype=np.float64)
    lap = g[:-2, 1:-1] + g[2:, 1:-1] + g[1:-1, :-2] + g[1:-1, 2:] - 4.0 * g[1:-1, 1:-1]
    return float(lap.var())


def laplacian_variance_reference(gray: np.ndarray) -> float:
    """Slow reference of :func:`laplacian_variance` (explicit loops; tests compare them)."""
    g = np.asarray(gray, dtype=np.float64)
    values = []
    for y in range(1, g.shape[0] - 1):
        for x in range(1, g.shape[1] - 1):
            values.append(g[y - 1, x] + g[y + 1, x] + g[y, x - 1] + g[y, x + 1] - 4.0 * g[y, x])
    return float(np.var(values))


def sharpest_per_window(scores: np.ndarray, count: int) -> list[int]:
    """Indices (increasing) of the highest score in each of ``min(count, len(scores))`` equal windows.

    Window ``k`` holds frames ``[floor(k n / c), floor((k + 1) n / c))``; ties keep the earliest frame.
    """
    scores = np.asarray(scores, dtype=np.float64)
    n = scores.size
    c = min(int(count), n)
    edges = (np.arange(c + 1) * n) // c
    return [int(lo + np.argmax(scores[lo:hi])) for lo, hi in zip(edges[:-1], edges[1:])]


def iter_frames(path: Path) -> Iterator[np.ndarray]:
    """Decoded (H, W, 3) uint8 frames of a video; DataError naming the file when it cannot be decoded."""
    import imageio.v3 as iio

    try:
        for frame in iio.imiter(path):
            yield np.asarray(frame)
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - any decoder failure is a user-data problem
        raise DataError(f"{path}: cannot decode video ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
                        "expected an mp4/mov/avi/mkv/webm file that ffmpeg reads") from None


def extract_video_frames(
    video: str | os.PathLike, target: str | os.PathLike, count: int,
    *, progress: Optional[Callable[[str], None]] = None,
) -> list[int]:
    """Write the sharpest frame of each of ``count`` windows of ``video`` as ``target/frame_NNNNN.png``
    (``target`` complete, renamed into place; an existing one is replaced). Returns the frame indices."""
    video, target = Path(video), Path(target)
    if int(count) < MIN_VIDEO_FRAMES:
        raise DataError(f"frames={count}: expected at least {MIN_VIDEO_FRAMES} frames to sample from the video")
    if not video.is_file():
        raise DataError(f"images={video}: video file not found")
    if progress:
        progress(f"[video] scoring the sharpness of every frame of {video.name}")
    scores = [laplacian_variance(grey(frame)) for frame in iter_frames(video)]
    if len(scores) < MIN_VIDEO_FRAMES:
        raise DataError(f"{video}: {len(scores)} decodable frame(s); expected at least {MIN_VIDEO_FRAMES}")
    chosen = sharpest_per_window(np.asarray(scores), int(count))
    wanted = set(chosen)
    tmp = target.parent / f".{target.name}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for index, frame in enumerate(iter_frames(video)):
        if index in wanted:
            write_png(tmp / f"frame_{index:05d}.png", frame[..., :3])
    if target.exists():
        shutil.rmtree(target)
    os.rename(tmp, target)
    if progress:
        progress(f"[video] kept {len(chosen)} of {len(scores)} frames (the sharpest of each window of "
                 f"~{len(scores) / len(chosen):.1f}) in {target}")
    return chosen
