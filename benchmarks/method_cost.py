"""DoF-NeRF's training time over NeRF's, measured in one run: ``python -m benchmarks.method_cost``.

Separate training runs on a shared 2-core machine differ by 7-34% in their step times (the repeats of
:mod:`benchmarks.scaling`), so a 5% overhead cannot be read from two runs made one after the other. Here
NeRF and DoF-NeRF train in one process with their steps interleaved (:mod:`dofnerf.train.interleave`):
step k of one, step k of the other, and so on, each with all threads for its own step, so a slow spell
of the machine falls on both. Each run is the ordinary ``train_run`` of its configuration (the
experiment, profile and backbone given here, ``method=nerf`` or ``method=dof``), at equal steps and
equal rays per step (``train.batch_rays`` is set to ``train.patch_size`` squared, a joint step's patch,
unless the profile already has it), from scratch (``force=true``).

Per scene it reports each run's training seconds (the curve's evaluations, the scatter cost probe and the
waits for the turn left out; the lens search included), the ratio DoF-NeRF / NeRF, the lens search as
its own line, the ratio without it, the median step times of both phases and the scatter probe ratio,
and each run's final all-in-focus PSNR. ``--control`` trains a second, identical NeRF in the same
rotation: its ratio to the first is what the measurement cannot tell from 1 (the noise floor).

The step columns compare the phases within the same window of the interleaved run: DoF-NeRF's
pretraining steps with NeRF's steps before the switch, its joint steps with NeRF's steps after it.

Written: ``<out>/method_cost.json`` and ``<out>/method_cost.md``; the runs stay in ``<out>/runs``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Optional

import lightning as L
from hydra.errors import CompactHydraException
import torch
from omegaconf import DictConfig, OmegaConf

from dofnerf.config import compose
from dofnerf.config.compose import plain_config
from dofnerf.errors import USER_ERROR_EXIT_CODE, DofnerfError
from dofnerf.io import atomic_write_json, atomic_write_text
from dofnerf.runs.machine import device_name, git_commit, set_threads
from dofnerf.runs.run import train_run
from dofnerf.train.callbacks import PlainProgressLog
from dofnerf.train.interleave import run_interleaved
from dofnerf.train.timing import median

#: The whole-run target: DoF-NeRF's training time at most this multiple of NeRF's.
TARGET_RATIO = 1.05
#: The runs of one scene, in the default rotation (``--control`` adds a second NeRF).
METHODS = ("nerf", "dof")
CONTROL = "nerf_again"


def run_config(experiment: str, scene: str, method: str, backbone: str, profile: Optional[str],
               extra: list[str], out: Path) -> DictConfig:
    """The composed config of one run, resolved (the runs train as coroutines, so nothing may read
    Hydra's global state later), at equal rays per step."""
    overrides = [f"experiment={experiment}", f"data.scene={scene}", f"method={method}", f"backbone={backbone}",
                 f"output_root={out}", "force=true", "reuse_from=null"]
    if profile:
        overrides.append(f"profile={profile}")
    cfg = compose(overrides + list(extra))
    patch_rays = int(cfg.train.patch_size) ** 2
    if int(cfg.train.batch_rays) != patch_rays:
        cfg = compose(overrides + list(extra) + [f"train.batch_rays={patch_rays}"])
    resolved = plain_config(cfg)
    resolved["hydra"] = {"runtime": {"choices": OmegaConf.to_container(cfg.hydra.runtime.choices, resolve=True)},
                         "overrides": OmegaConf.to_container(cfg.hydra.overrides, resolve=True)}
    return OmegaConf.create(resolved)


class StepTimes(L.Callback):
    """Keeps the module's per-step timings (``timings``: label -> milliseconds, in step order) when
    training ends; metrics.json has only their medians."""

    def __init__(self) -> None:
        self.timings: dict[str, list[float]] = {}

    def on_train_end(self, trainer, pl_module) -> None:
        self.timings = {k: list(v) for k, v in pl_module.timings.items()}


def job(cfg: DictConfig, run_dir: Path, progress_stream):
    """A :func:`~dofnerf.train.interleave.run_interleaved` job: ``train_run`` of ``cfg`` into ``run_dir``
    with plain progress lines into ``progress_stream``; returns ``(metrics, per-step timings)``. Every
    run gets the same progress callback (the Lightning bar is off in all), so that their per-step
    bookkeeping is the same; only one run's stream is the console."""
    progress = PlainProgressLog(int(cfg.train.steps), stream=progress_stream)

    def run(callbacks):
        times = StepTimes()
        metrics = train_run(cfg, run_dir, extra_callbacks=[progress, times, *callbacks])
        return metrics, times.timings

    return run


def phase_step_ms(timings: dict[str, list[float]], pretrain_steps: int, dof: bool) -> tuple[Optional[float], Optional[float]]:
    """Median step milliseconds of (the pretraining phase, the joint phase) of one run: a DoF-NeRF run's
    ``pretrain`` and ``joint`` + ``joint_rays`` steps; a NeRF run's steps before and after
    ``pretrain_steps`` (all labelled ``pretrain``), i.e. the same window of the interleaved run."""
    if dof:
        joint = timings.get("joint_step_ms", []) + timings.get("joint_rays_step_ms", [])
        return median(timings.get("pretrain_step_ms", [])), median(joint)
    steps = timings.get("pretrain_step_ms", [])
    return median(steps[:pretrain_steps]), median(steps[pretrain_steps:])


def scene_row(scene: str, metrics: dict[str, dict], phases: dict[str, tuple]) -> dict:
    """The table row of one scene from its runs' metrics.json contents (name -> metrics) and their
    :func:`phase_step_ms` (name -> (pretraining, joint) median ms; the DoF-NeRF joint median is over both
    kinds of joint step, patches and in-focus rays, as compared)."""
    nerf, dof = metrics["nerf"], metrics["dof"]
    (nerf_pre, nerf_joint), (dof_pre, dof_joint) = phases["nerf"], phases["dof"]
    lens = float(dof.get("lens_search_seconds") or 0.0)
    row = dict(
        scene=scene,
        steps=int(dof["steps"]),
        nerf_train_seconds=float(nerf["train_seconds"]),
        dof_train_seconds=float(dof["train_seconds"]),
        lens_search_seconds=lens,
        ratio=float(dof["train_seconds"]) / float(nerf["train_seconds"]),
        ratio_without_lens_search=(float(dof["train_seconds"]) - lens) / float(nerf["train_seconds"]),
        nerf_first_half_step_ms=nerf_pre,
        nerf_second_half_step_ms=nerf_joint,
        dof_pretrain_step_ms=dof_pre,
        dof_joint_step_ms=dof_joint,
        pretrain_step_ratio=_ratio(dof_pre, nerf_pre),
        joint_step_ratio=_ratio(dof_joint, nerf_joint),
        scatter_probe_ratio=dof["timing_ms"].get("scatter_overhead_ratio"),
        nerf_psnr=nerf["metrics"]["psnr"],
        dof_psnr=dof["metrics"]["psnr"],
    )
    if CONTROL in metrics:
        row["control_ratio"] = float(metrics[CONTROL]["train_seconds"]) / float(nerf["train_seconds"])
    return row


def _ratio(a: Optional[float], b: Optional[float]) -> Optional[float]:
    return a / b if a is not None and b else None


def summary(rows: list[dict]) -> dict:
    """Mean and largest ratio over the scenes, and whether every scene meets :data:`TARGET_RATIO`."""
    ratios = [r["ratio"] for r in rows]
    out = dict(mean_ratio=statistics.fmean(ratios), max_ratio=max(ratios),
               target_ratio=TARGET_RATIO, target_met=all(r <= TARGET_RATIO for r in ratios))
    controls = [r["control_ratio"] for r in rows if "control_ratio" in r]
    if controls:
        out["max_control_deviation"] = max(abs(c - 1.0) for c in controls)
    return out


def _fmt(value, pattern: str) -> str:
    return "-" if value is None else pattern.format(value)


def _phase_cell(nerf_ms: Optional[float], dof_ms: Optional[float], ratio: Optional[float]) -> str:
    return f"{_fmt(nerf_ms, '{:.2f}')} / {_fmt(dof_ms, '{:.2f}')} ({_fmt(ratio, '{:.3f}')})"


def markdown(result: dict) -> str:
    """The Markdown report of :func:`main`'s result."""
    control = any("control_ratio" in r for r in result["rows"])
    lines = [f"`{result['command']}`, {result['date']}, commit {result['commit'] or 'unknown'}, {result['device']}, "
             f"{result['threads']} threads; experiment={result['experiment']}, backbone={result['backbone']}, "
             f"profile={result['profile']}, rays per step {result['batch_rays']} in both methods; steps of the "
             f"runs interleaved in one process; wall {result['wall_seconds']:.0f} s.", "",
             "| scene | steps | NeRF train s | DoF-NeRF train s | DoF / NeRF | lens search s | DoF / NeRF without it "
             "| pretrain ms/step NeRF / DoF (ratio) | joint ms/step NeRF / DoF (ratio) | scatter probe | NeRF PSNR "
             "| DoF-NeRF PSNR |" + (" control NeRF / NeRF |" if control else ""),
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if control else "")]
    for r in result["rows"]:
        lines.append(
            f"| {r['scene']} | {r['steps']} | {r['nerf_train_seconds']:.2f} | {r['dof_train_seconds']:.2f} | "
            f"{r['ratio']:.3f} | {r['lens_search_seconds']:.2f} | {r['ratio_without_lens_search']:.3f} | "
            f"{_phase_cell(r['nerf_first_half_step_ms'], r['dof_pretrain_step_ms'], r['pretrain_step_ratio'])} | "
            f"{_phase_cell(r['nerf_second_half_step_ms'], r['dof_joint_step_ms'], r['joint_step_ratio'])} | "
            f"{_fmt(r['scatter_probe_ratio'], '{:.3f}')} | "
            f"{r['nerf_psnr']:.2f} | {r['dof_psnr']:.2f} |"
            + (f" {_fmt(r.get('control_ratio'), '{:.3f}')} |" if control else ""))
    s = result["summary"]
    lines += ["", f"DoF-NeRF / NeRF training time: mean {s['mean_ratio']:.3f}, largest {s['max_ratio']:.3f} "
              f"(target <= {s['target_ratio']:.2f}: {'met' if s['target_met'] else 'NOT met'})"
              + (f"; the control NeRF differs from the first by at most {100 * s['max_control_deviation']:.1f}%"
                 if "max_control_deviation" in s else "")]
    return "\n".join(lines) + "\n"


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/bench-method-cost")
    parser.add_argument("--scenes", default="cards,deep", help="built-in scenes (default cards,deep: Table 3's)")
    parser.add_argument("--experiment", default="bench/dof")
    parser.add_argument("--backbone", default="grid")
    parser.add_argument("--profile", default=None, help="profile (default: the experiment's)")
    parser.add_argument("--control", action="store_true", help="also train a second, identical NeRF (noise floor)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config override for every run (repeatable)")
    parser.add_argument("--quick", action="store_true", help="profile=smoke, one scene (for tests)")
    args = parser.parse_args(argv)
    if args.quick:
        args.profile, args.scenes = "smoke", args.scenes.split(",")[0]
    set_threads(args.threads)
    out = Path(args.out)
    scenes = [s for s in args.scenes.split(",") if s]
    names = list(METHODS) + ([CONTROL] if args.control else [])
    started = time.perf_counter()
    rows, batch_rays, profile = [], None, args.profile
    for position, scene in enumerate(scenes):
        extra = [f"threads={args.threads}", *args.set]
        configs = {name: run_config(args.experiment, scene, "nerf" if name != "dof" else "dof", args.backbone,
                                    args.profile, extra + ["trainer.enable_progress_bar=false"], out / "runs")
                   for name in names}
        batch_rays = int(configs["dof"].train.batch_rays)
        profile = profile or str(configs["dof"].hydra.runtime.choices.get("profile"))
        # who steps first alternates over the scenes; the control NeRF always steps last
        order = list(METHODS) if position % 2 == 0 else list(reversed(METHODS))
        order += [CONTROL] if args.control else []
        print(f"{scene}: training {', '.join(order)} with interleaved steps", flush=True)
        # progress lines of the DoF-NeRF run only (the runs step together; three interleaved logs read badly)
        with open(os.devnull, "w") as quiet:
            metrics = run_interleaved({name: job(configs[name], out / "runs" / scene / name,
                                                 sys.stdout if name == "dof" else quiet) for name in order})
        phases = {name: phase_step_ms(metrics[name][1], int(configs[name].train.pretrain_steps), name == "dof")
                  for name in metrics}
        row = scene_row(scene, {name: value[0] for name, value in metrics.items()}, phases)
        rows.append(row)
        print(f"{scene}: DoF-NeRF / NeRF {row['ratio']:.3f} (lens search {row['lens_search_seconds']:.2f} s; "
              f"without it {row['ratio_without_lens_search']:.3f})"
              + (f"; control {row['control_ratio']:.3f}" if "control_ratio" in row else ""), flush=True)
    result = dict(
        command=" ".join(["python -m benchmarks.method_cost", *(argv if argv is not None else sys.argv[1:])]),
        date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), commit=git_commit(),
        device=device_name(torch.device("cpu")), threads=args.threads, experiment=args.experiment,
        backbone=args.backbone, profile=profile, batch_rays=batch_rays, rows=rows, summary=summary(rows),
        wall_seconds=time.perf_counter() - started,
    )
    text = markdown(result)
    atomic_write_json(out / "method_cost.json", result)
    atomic_write_text(out / "method_cost.md", text)
    print(text)
    print(f"wrote {out / 'method_cost.json'}, {out / 'method_cost.md'}")
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except (DofnerfError, CompactHydraException) as error:  # a user error (unknown scene, backbone, key)
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(USER_ERROR_EXIT_CODE) from None
