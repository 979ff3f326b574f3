"""Pretraining step time against image size, measured in one process: ``python -m benchmarks.step_sizes``.

Whole training runs at different image sizes (:mod:`benchmarks.scaling`) are separate processes, and on a
shared 2-core machine one run's median step time moves by up to a third between processes, more than
the size effect to be measured. This benchmark builds the backbone of ``--backbone`` (the training
config of ``--profile``) once per image size of the built-in ``cards`` scene, in one process, and runs
their pretraining steps interleaved (step 1 of every size, then step 2 of every size, ...): each step
draws ``train.batch_rays`` rays with the training sampler, renders them, takes the photometric loss,
backpropagates and steps Adam, with the backbone's per-step hook (the grid's occupancy updates and
coarse-to-fine levels). A slow spell of the machine then falls on every size alike.

Printed and written (``<out>/step_sizes.json``, ``.md``): the median step milliseconds per size (steps
after ``--warmup``), their variation across sizes (max / min - 1) and the exponent ``b`` of
``ms ~ pixels^b``. It times the backbone's step, not the trainer's bookkeeping around it, which does not
depend on the image size.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Optional

import torch
import torch.nn.functional as F
from omegaconf import OmegaConf

from benchmarks.bench_scenes import bench_scene, scene_overrides
from benchmarks.scaling import fit_exponent, parse_size
from dofnerf.config import compose
from dofnerf.config.instantiate import instantiate
from dofnerf.data.from_config import load_scene_from_config
from dofnerf.data.samplers import RaySampler
from dofnerf.data.scene import scene_info_for
from dofnerf.io import atomic_write_json, atomic_write_text
from dofnerf.runs.machine import device_name, set_threads
from dofnerf.train.optim import build_optimizer
from dofnerf.train.timing import median


def build_cell(folder: Path, backbone: str, profile: str) -> dict:
    """The backbone, its optimiser and a training ray sampler for the scene in ``folder``."""
    cfg = compose([f"backbone={backbone}", "method=nerf", f"profile={profile}", *scene_overrides(folder)])
    scene = load_scene_from_config(cfg.data)
    model = instantiate(OmegaConf.create(OmegaConf.to_container(cfg.backbone, resolve=True)), "backbone",
                        scene_info=scene_info_for(scene))
    optimizer = build_optimizer(model, None, cfg.train, 0.0, lens_optimizer="adam")
    return dict(model=model, optimizer=optimizer, sampler=RaySampler(scene, int(cfg.train.batch_rays), seed=0),
                width=scene.width, height=scene.height, batch_rays=int(cfg.train.batch_rays))


def timed_step(cell: dict, step: int) -> float:
    """One pretraining step of ``cell`` (sample, render, loss, backward, Adam); its milliseconds."""
    started = time.perf_counter()
    model, optimizer = cell["model"], cell["optimizer"]
    model.on_train_step(step)
    batch = cell["sampler"].sample(step)
    out = model(batch["rays"], training=True)
    loss = F.mse_loss(out.rgb, batch["rgb"])
    for term in model.extra_losses(out, batch, step=step).values():
        loss = loss + term
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return (time.perf_counter() - started) * 1e3


def interleaved_medians(cells: list[dict], steps: int, warmup: int) -> list[dict]:
    """Run ``steps`` steps of every cell, round robin; per cell the median ms of the steps after
    ``warmup`` and the spread (max - min) / median of that cell's per-block medians (10 blocks)."""
    times: list[list[float]] = [[] for _ in cells]
    for step in range(steps):
        for i, cell in enumerate(cells):
            times[i].append(timed_step(cell, step))
    rows = []
    for cell, ms in zip(cells, times):
        kept = ms[warmup:]
        block = max(1, len(kept) // 10)
        blocks = [median(kept[j:j + block]) for j in range(0, len(kept) - block + 1, block)]
        mid = median(kept)
        rows.append(dict(width=cell["width"], height=cell["height"], pixels=cell["width"] * cell["height"],
                         batch_rays=cell["batch_rays"], steps_timed=len(kept), median_ms=mid,
                         block_spread=(max(blocks) - min(blocks)) / mid if mid and len(blocks) > 1 else None))
    return rows


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/bench-step-sizes")
    parser.add_argument("--sizes", default="128x96,256x192,504x378")
    parser.add_argument("--views", type=int, default=24)
    parser.add_argument("--backbone", default="grid")
    parser.add_argument("--profile", default="cpu")
    parser.add_argument("--steps", type=int, default=750, help="steps per size (default 750)")
    parser.add_argument("--warmup", type=int, default=250,
                        help="first steps per size left out (default 250: past the grid's coarse-to-fine levels at 100 and 200)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--aa-samples", type=int, default=4, help="scene rays per all-in-focus pixel")
    parser.add_argument("--lens-samples", type=int, default=16, help="scene rays per blurred pixel")
    parser.add_argument("--quick", action="store_true", help="32x24 and 48x36, 8 views, 12 steps (for tests)")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.views, args.steps, args.warmup, args.profile = "32x24,48x36", 8, 12, 2, "smoke"
        args.aa_samples, args.lens_samples = 1, 2
    if args.steps <= args.warmup or args.warmup < 0:
        raise SystemExit(f"error: --steps {args.steps} must exceed --warmup {args.warmup} (>= 0)")
    sizes = [parse_size(s) for s in args.sizes.split(",") if s]
    set_threads(args.threads)
    out = Path(args.out)
    started = time.perf_counter()
    cells = []
    for w, h in sizes:
        folder, seconds = bench_scene(out / "scenes", "cards", w, h, args.views, aa_samples=args.aa_samples,
                                      lens_samples=args.lens_samples)
        print(f"{folder.name}: {'generated in %.0f s' % seconds if seconds else 'cached'}", flush=True)
        cells.append(build_cell(folder, args.backbone, args.profile))
    rows = interleaved_medians(cells, args.steps, args.warmup)
    values = [r["median_ms"] for r in rows]
    result = dict(
        command=" ".join(["python -m benchmarks.step_sizes", *(argv if argv is not None else sys.argv[1:])]),
        date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), device=device_name(torch.device("cpu")),
        threads=args.threads, backbone=args.backbone, profile=args.profile, views=args.views, rows=rows,
        variation=max(values) / min(values) - 1.0 if len(values) > 1 else None,
        exponent=fit_exponent([r["pixels"] for r in rows], values), wall_seconds=time.perf_counter() - started,
    )
    md = [f"`{result['command']}`, {result['date']}, {result['device']}, {args.threads} threads; "
          f"{args.backbone} backbone, profile={args.profile}, {args.views} views, {args.steps} interleaved steps "
          f"per size ({args.warmup} left out); wall {result['wall_seconds']:.0f} s.", "",
          "| size | rays / step | steps timed | median ms / step | spread of 10 block medians |",
          "|---|---:|---:|---:|---:|"]
    for r in rows:
        spread = "-" if r["block_spread"] is None else f"{100 * r['block_spread']:.0f}%"
        md.append(f"| {r['width']}x{r['height']} | {r['batch_rays']} | {r['steps_timed']} | {r['median_ms']:.2f} | {spread} |")
    md += ["", "Variation across sizes (max / min - 1): "
           + ("-" if result["variation"] is None else f"{100 * result['variation']:.1f}%")
           + "; exponent of ms ~ pixels^b: " + ("-" if result["exponent"] is None else f"{result['exponent']:.3f}")]
    atomic_write_json(out / "step_sizes.json", result)
    atomic_write_text(out / "step_sizes.md", "\n".join(md) + "\n")
    print("\n".join(md))
    print(f"wrote {out / 'step_sizes.json'}, {out / 'step_sizes.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
