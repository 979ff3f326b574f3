"""Fit check of the grid backbone on a built-in scene (not a test; outside the installed package).

    python -m benchmarks.fitcheck --scene cards --steps 400 --lr-decay 0.1 --set sampler=field
    python -m benchmarks.fitcheck --bench --threads 2

Trains a :class:`~dofnerf.backbones.grid.model.GridBackbone` alone (no DoF plug-in) on random rays of a
scene's training views, loaded by the framework (:func:`dofnerf.data.from_config.load_scene_from_config`,
the size, views and holdout of the ``data: builtin`` config group, NDC rays): the built-in scene
``--scene`` (default: the framework's default scene, cards), its training images as generated (blurred
for the shallow-DoF mix), PSNR the mean over its all-in-focus test views against training wall time
(evaluation excluded). The optimiser is the framework's (:func:`dofnerf.train.optim.build_optimizer`:
one Adam group per ``param_groups()`` entry at the backbone's ``default_lrs()`` times ``--lr-scale``,
its Adam settings), the rate decays with :func:`dofnerf.dof.schedule.lr_at`, and PSNR is
:func:`dofnerf.runs.scores.psnr`. The quick loop behind the grid ablations in docs/backbones.md.

``--bench`` prints forward+backward milliseconds for 1024 rays and a 48x48 patch (2304 rays).
``--variant NAME:KEY=VALUE,...`` (repeatable) trains several variants *round-robin*, one step of each in
turn, each with its own optimiser and random streams (the same batches as a plain fit of it), so that
their times are measured under the same machine load; on a shared or throttled machine that is the only
way to compare milliseconds, since the same run can take 30% longer a few minutes later.
``--ema-decay D`` evaluates parameter averages (``train.ema_decay``, ``dofnerf.train.ema``).
"""

from __future__ import annotations

import argparse
import json
import time
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor

from dofnerf.api import Rays, SceneInfo
from dofnerf.backbones.grid.model import GridBackbone
from dofnerf.config import compose
from dofnerf.config.schema import TrainConfig
from dofnerf.data.from_config import load_scene_from_config
from dofnerf.data.rays import image_rays
from dofnerf.data.scene import SceneData, scene_info_for
from dofnerf.dof.schedule import lr_at
from dofnerf.runs.scores import psnr, psnr_from_mse
from dofnerf.train.ema import ParameterEMA
from dofnerf.train.optim import build_optimizer

#: The scene the fit check trains on by default: the framework's default scene (conf/data/builtin.yaml).
DEFAULT_SCENE = "cards"


@dataclass
class FitScene:
    """A scene in the fit-check layout: every view's rays and colours, view-major and row-major."""

    rays: Rays
    rgb: Tensor  # (V * H * W, 3)
    height: int
    width: int
    num_views: int
    test_views: tuple[int, ...]
    info: SceneInfo

    @classmethod
    def from_scene(cls, scene: SceneData) -> "FitScene":
        """The fit-check view of a loaded scene: all views, the scene's test views held out."""
        views = range(scene.num_images)
        rays = Rays.cat([image_rays(scene, v) for v in views])
        return cls(rays, scene.images.reshape(-1, 3), scene.height, scene.width, len(views),
                   tuple(int(i) for i in scene.test_ids), scene_info_for(scene))

    def held_out(self) -> tuple[int, ...]:
        return self.test_views

    def view_slice(self, v: int) -> slice:
        hw = self.height * self.width
        return slice(v * hw, (v + 1) * hw)


def builtin_scene(name: str = DEFAULT_SCENE, train_mix: str = "alternate", overrides: Sequence[str] = ()) -> FitScene:
    """A built-in benchmark scene (``dofnerf-scene list=true``) as the ``data: builtin`` config group
    loads it (its size, views and holdout; ``overrides``: more dofnerf-train overrides, e.g. a profile
    that sets another size), NDC rays."""
    cfg = compose([f"data.scene={name}", f"data.train_mix={train_mix}", "data.ndc=true", *overrides])
    return FitScene.from_scene(load_scene_from_config(cfg.data))


def make_optimizer(model: GridBackbone, lr_scale: float = 1.0) -> torch.optim.Optimizer:
    """The framework's optimiser for the backbone alone, every group at ``lr_scale`` times its default rate."""
    rates = {name: lr * lr_scale for name, lr in model.default_lrs().items()}
    train = TrainConfig(steps=1, pretrain_steps=0, group_lr=rates)
    return build_optimizer(model, None, train, lens_lr=0.0, lens_optimizer="adam")  # no lens: one Adam


def held_out_psnr(model: GridBackbone, scene: FitScene) -> tuple[float, dict]:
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

    def step(self, step: int, steps: int, scene: FitScene, train_idx: Tensor, batch: int,
             lr_decay: float) -> None:
        torch.set_rng_state(self.rng_state)
        model, opt = self.model, self.opt
        t0, c0 = time.perf_counter(), time.process_time()
        for group, base in zip(opt.param_groups, self.base_lrs):
            group["lr"] = lr_at(step, base_lr=base, decay_steps=max(steps, 1), decay_factor=lr_decay)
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

    def evaluate(self, step: int, scene: FitScene) -> dict:
        with self.ema.applied(self.params) if self.ema is not None else nullcontext():
            held_psnr, stats = held_out_psnr(self.model, scene)
        mse = sum(self.train_mse) / max(len(self.train_mse), 1)
        train_psnr = psnr_from_mse(mse) if self.train_mse else float("nan")
        self.train_mse.clear()
        rec = {"step": step, "train_s": round(self.train_s, 2), "cpu_s": round(self.cpu_s, 2),
               "psnr": round(held_psnr, 2), "train_psnr": round(train_psnr, 2),
               "field_evals_per_ray": round(stats["field_evals_per_ray"], 1),
               "fine_evals_per_ray": round(stats["fine_evals_per_ray"], 1),
               "color_evals_per_ray": round(stats["color_evals_per_ray"], 1),
               "occupied": round(stats["occupied_fraction"], 3)}
        self.history.append(rec)
        return rec


def fit_variants(models: dict[str, GridBackbone], scene: FitScene, steps: int, batch: int,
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


def fit(model: GridBackbone, scene: FitScene, steps: int, batch: int, eval_every: int,
        seed: int = 0, log=print, lr_scale: float = 1.0, lr_decay: float = 1.0,
        ema_decay: float | None = None) -> list[dict]:
    """Train one model (:func:`fit_variants` with one variant)."""
    return fit_variants({"model": model}, scene, steps, batch, eval_every, seed=seed, log=log,
                        lr_scale=lr_scale, lr_decay=lr_decay, ema_decay=ema_decay)["model"]


def bench(model: GridBackbone, scene: FitScene, repeats: int = 10) -> dict:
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


def _patch_index(scene: FitScene, p: int) -> Tensor:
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
    ap.add_argument("--scene", default=DEFAULT_SCENE, help="the built-in scene (dofnerf-scene list=true)")
    ap.add_argument("--train-mix", default="alternate", help="alternate | f4_obj | f4_bak | f11")
    ap.add_argument("--bench", action="store_true", help="time forward+backward instead of fitting")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="constructor overrides, values as JSON (e.g. num_samples=24)")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME:KEY=VALUE,...",
                    help="train this variant too (round-robin with the others); NAME: alone is the defaults")
    ap.add_argument("--ema-decay", type=float, default=None, help="evaluate parameter averages (train.ema_decay)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    kwargs = {k: _value(v) for k, v in (s.split("=", 1) for s in args.set)}
    scene = builtin_scene(args.scene, args.train_mix)
    variants = dict(parse_variant(v) for v in args.variant) if args.variant else {"model": {}}
    models = {}
    for name, extra in variants.items():
        torch.manual_seed(args.seed)  # every variant starts from the initialisation its seed gives
        models[name] = GridBackbone(scene_info=scene.info, **{**kwargs, **extra})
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
