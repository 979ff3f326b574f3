"""Built-in scenes for the benchmarks at any size, view count and Monte-Carlo sample count.

The built-in scenes are rendered by Monte-Carlo ray tracing on the CPU (``dofnerf.data.scenes``): at
their default sample counts (64 rays per all-in-focus pixel, 256-400 per blurred one) one 504x378 view
takes minutes on 2 cores. Cost benchmarks (time per step, memory, lens search, render time) do not depend
on the images' Monte-Carlo noise, so they may render with fewer samples (``aa_samples``,
``lens_samples``); the geometry, cameras and lenses are the same, only the images are noisier. Every
such scene is a folder in the DoF-NeRF layout under ``root`` (generated once, atomically: into a
temporary sibling renamed into place), trained with ``data=path``.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path
from typing import Optional

from dofnerf.data.layout import LENS_TRUTH_FILE
from dofnerf.data.scenes.generate import generate_scene


def scene_key(name: str, width: int, height: int, views: int, aa_samples: Optional[int],
              lens_samples: Optional[int]) -> str:
    """Folder name of a benchmark scene: ``<name>-<W>x<H>-n<views>-aa<aa>-ls<lens>`` (``d``: default)."""
    aa = "d" if aa_samples is None else str(int(aa_samples))
    ls = "d" if lens_samples is None else str(int(lens_samples))
    return f"{name}-{width}x{height}-n{views}-aa{aa}-ls{ls}"


def bench_scene(root: str | os.PathLike, name: str, width: int, height: int, views: int, *,
                aa_samples: Optional[int] = None, lens_samples: Optional[int] = None) -> tuple[Path, float]:
    """(scene folder, seconds spent generating it; 0 when it already existed)."""
    root = Path(root)
    final = root / scene_key(name, width, height, views, aa_samples, lens_samples)
    if (final / LENS_TRUTH_FILE).is_file():
        return final, 0.0
    tmp = root / f".{final.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        generate_scene(name, tmp, width=width, height=height, num_views=views, aa_samples=aa_samples,
                       lens_samples=lens_samples)
        if final.exists():
            shutil.rmtree(final)  # an incomplete folder of an interrupted run (no lens_truth.json)
        os.rename(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final, time.perf_counter() - t0


def scene_overrides(folder: Path) -> list[str]:
    """dofnerf-train overrides that train on a benchmark scene folder."""
    return ["data=path", f"data.root={folder}", "data.layout=triplet", "data.train_mix=alternate",
            f"data.scene={folder.name}"]
