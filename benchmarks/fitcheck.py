"""Standalone fit check of the grid backbone on a synthetic forward-facing scene (no data files).

    python -m benchmarks.fitcheck --steps 1500 --threads 2
    python -m benchmarks.fitcheck --bench --threads 2
    python -m benchmarks.fitcheck --scene cards --steps 400 --lr-decay 0.1 --set sampler=field

The scene: a few axis-aligned textured rectangles at different depths in front of a textured
background wall, seen by a small grid of forward-facing pinhole cameras (NDC rays from
``dofnerf.data.rays``). Ground-truth colours come from exact ray-plane intersections. The fit trains on
random rays of the training views with Adam (one group per ``param_groups()`` entry, lr from
``default_lrs()``) and prints held-out-view PSNR against training wall time (evaluation excluded).
``--bench`` prints forward+backward milliseconds for 1024 rays and a 48x48 patch (2304 rays).
``--variant NAME:KEY=VALUE,...`` (repeatable) trains several variants *round-robin*, one step of each in
turn, each with its own optimiser and random streams (the same batches as a plain fit of it), so that
their times are measured under the same machine load; on a shared or throttled machine that is the only
way to compare milliseconds, since the same run can take 30% longer a few minutes later.
``--ema-decay D`` evaluates parameter averages (``train.ema_decay``, ``dofnerf.train.ema``).
``--scene NAME`` fits a built-in scene instead (its training images, blurred as generated; PSNR is the
mean over its all-in-focus test views): the quick loop behind the grid ablations in docs/backbones.md.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from contextlib import nullcontext
from dataclasses import dataclass

import torch
from torch import Tensor

from dofnerf.api import Rays, SceneInfo
from dofnerf.backbones.grid.model import GridBackbone
from dofnerf.data.rays import grid_pixels, make_rays
from dofnerf.train.ema import ParameterEMA

#: (z_world, x0, x1, y0, y1, texture frequency, colour phase) of each rectangle, nearest first; the
#: last one is the background wall and covers every camera's view.
PLANES: tuple[tuple[float, ...], ...] = (
    (-1.6, -0.55, 0.05, -0.35, 0.25, 9.0, 0.0),
    (-2.6, -0.2, 0.9, -0.6, 0.1, 6.0, 2.0),
    (-4.0, -0.9, 0.4, 0.0, 0.9, 4.0, 4.0),
    (-8.0, -1e3, 1e3, -1e3, 1e3, 1.5, 1.0),
)


def texture(x: Tensor, y: Tensor, freq: float, phase: float) -> Tensor:
    """Colour (P, 3) in [0, 1] of a plane at in-plane coordinates x, y (P,) (world units)."""
    checker = ((torch.floor(x * freq / math.pi) + torch.floor(y * freq / math.pi)) % 2) * 0.3
    chans = [0.35 + 0.3 * torch.sin(freq * (x + 0.5 * y) + phase + 2.1 * c) for c in range(3)]
    return (torch.stack(chans, dim=-1) + checker[:, None]).clamp(0.0, 1.0)


def trace_colour(origins: Tensor, directions: Tensor) -> Tensor:
    """Exact colour of world rays (P, 3), (P, 3) -> (P, 3): the first rectangle hit."""
    best_s = torch.full(origins.shape[:1], float("inf"), dtype=origins.dtype)
    colour = torch.zeros_like(origins)
    for z, x0, x1, y0, y1, freq, phase in PLANES:
        s = (z - origins[:, 2]) / directions[:, 2]
        hit = origins + s[:, None] * directions
        inside = (hit[:, 0] >= x0) & (hit[:, 0] <= x1) & (hit[:, 1] >= y0) & (hit[:, 1] <= y1) & (s > 0)
        better = inside & (s < best_s)
        best_s = torch.where(better, s, best_s)
        colour = torch.where(better[:, None], texture(hit[:, 0], hit[:, 1], freq, phase), colour)
    return colour


@dataclass
class SyntheticScene:
    rays: Rays  # all rays of all views, view-major, row-major
    rgb: Tensor  # (V * H * W, 3)
    height: int
    width: int
    num_views: int
    test_view: int
    #: every held-out view (PSNR is their mean); the synthetic scene has one, ``test_view``
    test_views: tuple[int, ...] = ()

    def held_out(self) -> tuple[int, ...]:
        return self.test_views or (self.test_view,)

    def view_slice(self, v: int) -> slice:
        hw = self.height * self.width
        return slice(v * hw, (v + 1) * hw)


def make_scene(height: int = 96, width: int = 128, grid: int = 3, baseline: float = 0.12) -> SyntheticScene:
    """A grid x grid array of cameras (spacing ``baseline``) looking down -z; the centre one is test."""
    focal = 1.1 * width
    pixels = grid_pixels(height, width)
    parts, colours = [], []
    offsets = torch.linspace(-baseline, baseline, grid)
    view = 0
    for oy in offsets.tolist():
        for ox in offsets.tolist():
            c2w = torch.eye(4)[:3].clone()
            c2w[:, 3] = torch.tensor([ox, oy, 0.0])
            ids = torch.full((pixels.shape[0],), view, dtype=torch.int64)
            world = make_rays(c2w, pixels, ids, height=height, width=width, focal_px=focal, ndc=False,
                              ndc_near=1.0, near=0.0, far=1.0)
            colours.append(trace_colour(world.origins, world.directions))
            parts.append(make_rays(c2w, pixels, ids, height=height, width=width, focal_px=focal, ndc=True,
                                   ndc_near=1.0, near=0.0, far=1.0))
            view += 1
    return SyntheticScene(Rays.cat(parts), torch.cat(colours), height, width, view, test_view=view // 2)


def builtin_scene(name: str, train_mix: str = "alternate") -> SyntheticScene:
    """A built-in benchmark scene (``dofnerf-scene list=true``) in the fit-check layout: the size, views
    and holdout of the ``data: builtin`` config group, NDC rays."""
    from omegaconf import OmegaConf

    from dofnerf.config import compose
    from dofnerf.data.from_config import load_scene_from_config
    from dofnerf.data.rays import image_rays

    cfg = compose([f"data.scene={name}", f"data.train_mix={train_mix}", "data.ndc=true"])
    scene = load_scene_from_config(OmegaConf.to_container(cfg.data, resolve=True))
    views = range(scene.images.shape[0])
    rays = Rays.cat([image_rays(scene, v) for v in views])
    test = tuple(int(i) for i in scene.test_ids)
    return SyntheticScene(rays, scene.images.reshape(-1, 3), scene.height, scene.width, len(views),
                          test_view=test[0], test_views=test)


def ndc_scene_info(num_images: int) -> SceneInfo:
    return SceneInfo(ndc=True, near=0.0, far=1.0, ndc_near=1.0,
                     scene_bbox=((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)), num_images=num_images)


def psnr(a: Tensor, b: Tensor) -> float:
    mse = float((a.detach() - b.detach()).square().mean())
    return -10.0 * math.log10(max(mse, 1e-12))


def make_optimizer(model: GridBackbone, lr_scale: float = 1.0) -> torch.optim.Optimizer:
    lrs = model.default_lrs()
    groups = [{"params": p, "lr": lrs[name] * lr_scale, "name": name}
              for name, p in model.param_groups().items()]
    return torch.optim.Adam(groups, fused=True, **model.adam_defaults())  # the settings dofnerf-train uses


def held_out_psnr(model: GridBackbone, scene: SyntheticScene) -> tuple[float, dict]:
    """Mean PSNR over the held-out views and the stats of the last one."""
    values = []
    for v in scene.held_out():
        out = model.render_rays_chunked(scene.rays[scene.view_slice(v)], chunk=8192)
        values.append(psnr(out.rgb, scene.rgb[scene.view_slice(v)]))
    return sum(values) / len(values), out.stats


class _FitRun:
    """One model's training state in :func:`fit_variants`: optimiser, batch generator, global RNG state,
    parameter averages and its log."""

    def __init__(self, model: GridBackbone, seed: int, lr_scale: float, ema_decay: float | None) -> None:
        self.model = model
        self.opt = make_optimizer(model, lr_scale)
        self.base_lrs = [g["lr"] for g in self.opt.param_groups]
        self.gen = torch.Generator().manual_seed(seed)
        # the global generator (sample jitter, occupancy jitter) is saved and restored around every
        # step, so that round-robin variants do not draw from each other's stream
        self.rng_state = torch.Generator().manual_seed(seed).get_state()
        self.params = [p for p in model.parameters() if p.requires_grad]
        self.ema = (ParameterEMA([(str(i), p) for i, p in enumerate(self.params)], ema_decay)
                    if ema_decay is not None else None)
        self.history: list[dict] = []
        self.train_s = self.cpu_s = 0.0
        self.train_mse: list[float] = []

    def step(self, step: int, steps: int, scene: SyntheticScene, train_idx: Tensor, batch: int,
             lr_decay: float) -> None:
        torch.set_rng_state(self.rng_state)
        model, opt = self.model, self.opt
        t0, c0 = time.perf_counter(), time.process_time()
        for group, base in zip(opt.param_groups, self.base_lrs):
            group["lr"] = base * lr_decay ** (step / max(steps, 1))
        if model.on_train_step(step) and self.ema is not None:
            self.ema.reset(self.params)
        sel = train_idx[torch.randint(len(train_idx), (batch,), generator=self.gen)]
        out = model(scene.rays[sel], training=True)
        loss = (out.rgb - scene.rgb[sel]).square().mean()
        self.train_mse.append(float(loss.detach()))
        for v in model.extra_losses(out, {}, step=step).values():
            loss = loss + v
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if self.ema is not None:
            self.ema.update(self.params)
        self.train_s += time.perf_counter() - t0
        self.cpu_s += time.process_time() - c0
        self.rng_state = torch.get_rng_state()

    def evaluate(self, step: int, scene: SyntheticScene) -> dict:
        with self.ema.applied(self.params) if self.ema is not None else nullcontext():
            held_psnr, stats = held_out_psnr(self.model, scene)
        mse = sum(self.train_mse) / max(len(self.train_mse), 1)
        train_psnr = -10.0 * math.log10(max(mse, 1e-12)) if self.train_mse else float("nan")
        self.train_mse.clear()
        rec = {"step": step, "train_s": round(self.train_s, 2), "cpu_s": round(self.cpu_s, 2),
               "psnr": round(held_psnr, 2), "train_psnr": round(train_psnr, 2),
               "field_evals_per_ray": round(stats["field_evals_per_ray"], 1),
               "fine_evals_per_ray": round(stats["fine_evals_per_ray"], 1),
               "color_evals_per_ray": round(stats["color_evals_per_ray"], 1),
               "occupied": round(stats["occupied_fraction"], 3)}
        self.history.append(rec)
        return rec


def fit_variants(models: dict[str, GridBackbone], scene: SyntheticScene, steps: int, batch: int,
                 eval_every: int, seed: int = 0, log=print, lr_scale: float = 1.0, lr_decay: float = 1.0,
                 ema_decay: float | None = None) -> dict[str, list[dict]]:
    """Train every model on random rays of the training views, one step of each in turn; returns each
    one's (step, seconds, psnr, stats) log. Every model gets the batches and random draws that
    :func:`fit` would give it alone (tested); evaluation time is excluded from the seconds.

    ``lr_decay``: every rate falls exponentially to this fraction of itself by the last step.
    ``ema_decay``: evaluate parameter averages with this decay (``train.ema_decay``).
    """
    held_out = scene.held_out()
    train_idx = torch.cat([torch.arange(scene.rgb.shape[0])[scene.view_slice(v)]
                           for v in range(scene.num_views) if v not in held_out])
    runs = {name: _FitRun(model, seed, lr_scale, ema_decay) for name, model in models.items()}
    for step in range(steps + 1):
        if step % eval_every == 0 or step == steps:
            for name, run in runs.items():
                rec = run.evaluate(step, scene)
                log(json.dumps({"variant": name, **rec}) if len(runs) > 1 else json.dumps(rec))
        if step == steps:
            break
        for run in runs.values():
            run.step(step, steps, scene, train_idx, batch, lr_decay)
    return {name: run.history for name, run in runs.items()}


def fit(model: GridBackbone, scene: SyntheticScene, steps: int, batch: int, eval_every: int,
        seed: int = 0, log=print, lr_scale: float = 1.0, lr_decay: float = 1.0,
        ema_decay: float | None = None) -> list[dict]:
    """Train one model (:func:`fit_variants` with one variant)."""
    return fit_variants({"model": model}, scene, steps, batch, eval_every, seed=seed, log=log,
                        lr_scale=lr_scale, lr_decay=lr_decay, ema_decay=ema_decay)["model"]


def bench(model: GridBackbone, scene: SyntheticScene, repeats: int = 10) -> dict:
    """Median forward+backward ms for 1024 random rays and a 48x48 patch (2304 rays)."""
    res = {}
    for field in model.fields:  # time the final (most expensive) resolution
        field.set_level(field.max_level)
    hw = scene.height * scene.width
    for name, n in (("rays_1024", 1024), ("patch_48x48", 2304)):
        times = []
        for r in range(repeats + 2):
            sel = torch.randint(hw, (n,)) if name == "rays_1024" else _patch_index(scene, 48)
            rays = scene.rays[sel]
            t0 = time.perf_counter()
            out = model(rays, training=True)
            loss = (out.rgb - scene.rgb[sel]).square().mean()
            for v in model.extra_losses(out, {}, step=0).values():
                loss = loss + v
            loss.backward()
            if r >= 2:
                times.append((time.perf_counter() - t0) * 1e3)
            model.zero_grad(set_to_none=True)
        res[name + "_ms"] = round(sorted(times)[len(times) // 2], 1)
        res[name + "_field_evals_per_ray"] = round(out.stats["field_evals_per_ray"], 1)
    return res


def _patch_index(scene: SyntheticScene, p: int) -> Tensor:
    y0 = int(torch.randint(scene.height - p + 1, ()))
    x0 = int(torch.randint(scene.width - p + 1, ()))
    ys, xs = torch.meshgrid(torch.arange(y0, y0 + p), torch.arange(x0, x0 + p), indexing="ij")
    return (ys * scene.width + xs).reshape(-1)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--eval-every", type=int, default=250)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lr-scale", type=float, default=1.0, help="multiplies every default_lrs() entry")
    ap.add_argument("--lr-decay", type=float, default=1.0, help="final fraction of every rate (exponential)")
    ap.add_argument("--scene", default=None, help="fit this built-in scene instead of the synthetic one")
    ap.add_argument("--train-mix", default="alternate", help="with --scene: alternate | f4_obj | f4_bak | f11")
    ap.add_argument("--bench", action="store_true", help="time forward+backward instead of fitting")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="constructor overrides, values as JSON (e.g. num_samples=24)")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME:KEY=VALUE,...",
                    help="train this variant too (round-robin with the others); NAME: alone is the defaults")
    ap.add_argument("--ema-decay", type=float, default=None, help="evaluate parameter averages (train.ema_decay)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    kwargs = {k: _value(v) for k, v in (s.split("=", 1) for s in args.set)}
    scene = builtin_scene(args.scene, args.train_mix) if args.scene else make_scene()
    variants = dict(parse_variant(v) for v in args.variant) if args.variant else {"model": {}}
    models = {}
    for name, extra in variants.items():
        torch.manual_seed(args.seed)  # every variant starts from the initialisation its seed gives
        models[name] = GridBackbone(scene_info=ndc_scene_info(scene.num_views), **{**kwargs, **extra})
    if args.bench:
        for name, model in models.items():
            print(json.dumps({"variant": name, **bench(model, scene)}))
        return
    histories = fit_variants(models, scene, args.steps, args.batch, args.eval_every, seed=args.seed,
                             lr_scale=args.lr_scale, lr_decay=args.lr_decay, ema_decay=args.ema_decay)
    if len(histories) > 1:
        print("\nvariant: step:train_s/psnr")
        for name, history in histories.items():
            print(f"{name}: " + " ".join(f"{r['step']}:{r['train_s']}/{r['psnr']}" for r in history))


def parse_variant(text: str) -> tuple[str, dict]:
    """``NAME:KEY=VALUE,KEY=VALUE`` -> (NAME, constructor overrides); values as in ``--set``. A value
    holding commas (a list) is written with ``;`` between its items: ``resolutions=[17;65]``."""
    name, _, rest = text.partition(":")
    if not name:
        raise SystemExit(f"error: --variant {text!r}: expected NAME:KEY=VALUE,...")
    pairs = {}
    for item in filter(None, rest.split(",")):
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"error: --variant {text!r}: {item!r} is not KEY=VALUE")
        pairs[key] = _value(value.replace(";", ","))
    return name, pairs


def _value(text: str):
    """A --set value: JSON where it parses (numbers, lists, true), else the bare string (sampler=field)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


if __name__ == "__main__":
    main()
