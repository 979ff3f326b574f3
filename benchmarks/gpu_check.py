"""The prepared GPU check: ``benchmarks/gpu_check.sh [--out DIR]`` or ``python -m benchmarks.gpu_check``.

One command for the first machine with a CUDA device; under 8 minutes on one GPU. It writes
``<out>/gpu_check.json`` and ``<out>/gpu_check.md`` (both atomically) with:

1. ``scatter_correctness``: ``scatter_defocus`` on the device in float32 against the CPU float64
   references, on random and hard inputs (black radiance, radii at and next to integers, a radius larger
   than the image, all radii 0, a one-pixel image, polygonal kernels): values against the literal
   Algorithm 1 (``scatter_defocus_reference``) and the gradients of a random projection of the output
   with respect to radiance and defocus against the plain-autograd float64 gather
   (``scatter_defocus_simple``), as the largest error relative to the largest reference magnitude;
2. ``scatter_timing``: forward and forward + backward milliseconds of ``scatter_defocus`` at 504x378 for
   max radius 5, 10 and 20 px (median of repeats, device synchronised);
3. ``training``: short ``profile=paper`` runs (the paper's rays, patches, samples and network sizes) of
   the NeRF and grid backbones, with ``method=nerf`` and ``method=dof``, through the real training path
   (``dofnerf.runs.run.train_run``): steps per second of each phase, the scatter's overhead ratio measured
   inside the DoF run (the same patch step timed with and without the scatter, ``timing_ms``), peak
   memory;
4. ``amp_step``: a few steps of both phases under ``train.precision=bf16-mixed``: did they run, is the loss
   finite;
5. ``peak_memory_mb``: the largest peak over all steps (CUDA: ``max_memory_allocated``).

``--dry`` runs every step at a tiny size on the CPU (scatter timings at 48x36, ``profile=smoke``
trainings) and writes the same keys; it proves the script, not the GPU. Without a CUDA device and
without ``--dry`` the check exits with one message and status 2. A step that raises is recorded with its
error (``status: error``) and the others still run; the exit status is then 1. Targets (issue figures)
are listed under ``targets`` with pass / fail / null (null: not measurable in this mode).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import statistics
import sys
import time
import traceback
from pathlib import Path
from typing import Callable, Optional

import torch

from benchmarks.bench_scenes import bench_scene, scene_overrides
from dofnerf.io import atomic_write_json, atomic_write_text
from dofnerf.ops.scatter import scatter_defocus, scatter_defocus_simple
from dofnerf.ops.scatter_reference import scatter_defocus_reference
from dofnerf.runs.machine import cpu_model, peak_memory_mb

#: Version of the gpu_check.json layout.
SCHEMA_VERSION = 1
#: Exit status when no CUDA device is present and --dry was not given (a user error: wrong machine).
NO_DEVICE_EXIT = 2
#: The issue's target: the device scatter (float32) within this relative error of the float64 reference.
VALUE_REL_TOL = 1e-5
#: Gradient tolerance (relative to the largest reference gradient). Gradients of a float32 op sum many
#: more rounded terms (the backward gathers every offset twice) than the forward, so they get 10x the
#: value tolerance; a wrong mask or weight derivative gives errors of order 1e-2 or more.
GRAD_REL_TOL = 1e-4
#: Smallest reference magnitude a relative error divides by (an all-zero reference gives absolute errors).
REL_ERR_FLOOR = 1e-12
#: The issue's targets on an H100-class card.
SCATTER_FWD_BWD_TARGET_MS = 5.0
DOF_OVERHEAD_TARGET = 1.05
#: The whole check must finish within this on one GPU (gpu_check.sh enforces it with ``timeout``).
TIME_BUDGET_S = 480


def sizes(dry: bool) -> dict:
    """The sizes of each step: the real check or the tiny CPU dry run (same keys).

    The training scene is the built-in ``cards`` scene rendered with few Monte-Carlo samples
    (:mod:`benchmarks.bench_scenes`: same geometry and lenses, noisier images; steps per second do not
    depend on the noise), 8 views, so that generating it takes seconds, not the check's budget."""
    if dry:
        return dict(timing_size=[48, 36], timing_radii=[5, 10, 20], timing_repeats=2,
                    scene=dict(width=32, height=24, views=8, aa_samples=2, lens_samples=4),
                    train_profile="smoke", train_overrides=[], amp_steps=4)
    return dict(timing_size=[504, 378], timing_radii=[5, 10, 20], timing_repeats=10,
                # the paper's LLFF size at factor 8
                scene=dict(width=504, height=378, views=8, aa_samples=4, lens_samples=16),
                # 600 steps: 300 of each phase, five probes of the scatter cost in the joint phase
                train_profile="paper",
                train_overrides=["train.steps=600", "train.pretrain_steps=300", "eval.curve_every=300",
                                 "checkpoint.every_steps=600"],
                amp_steps=20)


# ---------------------------------------------------------------------------------------------- inputs
def correctness_cases() -> list[dict]:
    """The random and hard inputs of the correctness step: name, shape (B, H, W, C), how S is made, gamma,
    kernel. Small enough for the python-loop float64 reference (a few thousand source pixels each)."""
    return [
        dict(name="random_round", kind="random", shape=(2, 24, 32, 3), max_r=6.0, gamma=2.0, blades=None),
        dict(name="random_gamma4", kind="random", shape=(1, 20, 28, 3), max_r=4.5, gamma=4.0, blades=None),
        dict(name="random_hexagon", kind="random", shape=(1, 20, 28, 3), max_r=5.0, gamma=2.0, blades=6,
             rotation=0.3),
        dict(name="black_radiance", kind="black", shape=(1, 16, 20, 3), max_r=3.0, gamma=2.0, blades=None),
        dict(name="integer_radii", kind="integer", shape=(1, 18, 22, 3), max_r=4.0, gamma=2.0, blades=None),
        dict(name="radius_beyond_image", kind="random", shape=(1, 10, 12, 3), max_r=30.0, gamma=2.0,
             blades=None),
        dict(name="all_radii_zero", kind="zero", shape=(1, 12, 16, 3), max_r=0.0, gamma=2.0, blades=None),
        dict(name="one_pixel", kind="random", shape=(1, 1, 1, 3), max_r=2.5, gamma=2.0, blades=None),
        dict(name="pentagon_integer_radii", kind="integer", shape=(1, 16, 16, 3), max_r=3.0, gamma=2.0,
             blades=5, rotation=0.0),
    ]


def make_inputs(case: dict, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """(radiance (B, H, W, C), defocus (B, H, W)) float32 on the CPU for a case of
    :func:`correctness_cases`; ``integer`` puts radii at, just below and just above integers."""
    g = torch.Generator().manual_seed(seed)
    B, H, W, C = case["shape"]
    rad = torch.rand(B, H, W, C, generator=g, dtype=torch.float64)
    if case["kind"] == "black":
        rad[:, : H // 2] = 0.0
    max_r = float(case["max_r"])
    if case["kind"] == "zero":
        S = torch.zeros(B, H, W, dtype=torch.float64)
    elif case["kind"] == "integer":
        n = torch.randint(0, int(max_r) + 1, (B, H, W), generator=g).double()
        shift = torch.tensor([0.0, -1e-6, 1e-6], dtype=torch.float64)[torch.randint(0, 3, (B, H, W), generator=g)]
        sign = torch.where(torch.rand(B, H, W, generator=g) < 0.5, -1.0, 1.0).double()
        S = sign * (n + shift).clamp(min=0.0)
    else:
        S = (torch.rand(B, H, W, generator=g, dtype=torch.float64) * 2 - 1) * max_r
        S.view(-1)[0] = max_r
    return rad.float(), S.float()


def rel_err(value: torch.Tensor, reference: torch.Tensor) -> float:
    """max |value - reference| / max(max |reference|, REL_ERR_FLOOR), in float64."""
    value, reference = value.detach().double().cpu(), reference.detach().double().cpu()
    scale = max(float(reference.abs().max()), REL_ERR_FLOOR) if reference.numel() else 1.0
    return float((value - reference).abs().max()) / scale if reference.numel() else 0.0


# ------------------------------------------------------------------------------------------------ steps
def check_scatter_case(case: dict, device: str) -> dict:
    """One correctness case: value and gradient errors of the device float32 op against float64 CPU."""
    rad, S = make_inputs(case)
    kw = dict(gamma=case["gamma"], blades=case.get("blades"), rotation=case.get("rotation", 0.0))
    a = rad.detach().clone().to(device).requires_grad_()
    b = S.detach().clone().to(device).requires_grad_()
    out = scatter_defocus(a, b, **kw)
    projection = torch.rand(out.shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    (out * projection.to(device=device, dtype=out.dtype)).sum().backward()
    reference = scatter_defocus_reference(rad.double(), S.double(), **kw)
    a64 = rad.detach().double().requires_grad_()
    b64 = S.detach().double().requires_grad_()
    (scatter_defocus_simple(a64, b64, **kw) * projection).sum().backward()
    row = dict(
        name=case["name"], shape=list(case["shape"]), gamma=case["gamma"], blades=case.get("blades"),
        value_rel_err=rel_err(out, reference),
        grad_radiance_rel_err=rel_err(a.grad, a64.grad),
        grad_defocus_rel_err=rel_err(b.grad, b64.grad),
        finite=bool(torch.isfinite(out).all() and torch.isfinite(a.grad).all() and torch.isfinite(b.grad).all()),
    )
    row["pass"] = bool(row["finite"] and row["value_rel_err"] <= VALUE_REL_TOL
                       and max(row["grad_radiance_rel_err"], row["grad_defocus_rel_err"]) <= GRAD_REL_TOL)
    return row


def step_scatter_correctness(device: str, cfg: dict, log: Callable[[str], None]) -> dict:
    rows = []
    for case in correctness_cases():
        row = check_scatter_case(case, device)
        log(f"  {row['name']:<24} value {row['value_rel_err']:.1e}  grad radiance {row['grad_radiance_rel_err']:.1e}"
            f"  grad defocus {row['grad_defocus_rel_err']:.1e}  {'PASS' if row['pass'] else 'FAIL'}")
        rows.append(row)
    return dict(
        device=device, dtype="float32", value_tolerance=VALUE_REL_TOL, grad_tolerance=GRAD_REL_TOL, cases=rows,
        max_value_rel_err=max(r["value_rel_err"] for r in rows),
        max_grad_rel_err=max(max(r["grad_radiance_rel_err"], r["grad_defocus_rel_err"]) for r in rows),
        passed=all(r["pass"] for r in rows),
    )


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def median_ms(fn: Callable[[], None], device: str, repeats: int) -> float:
    """Median wall milliseconds of ``fn()`` over ``repeats`` calls after one warm-up (device synchronised)."""
    fn()
    _sync(device)
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def step_scatter_timing(device: str, cfg: dict, log: Callable[[str], None]) -> dict:
    W, H = cfg["timing_size"]
    rows = []
    for max_r in cfg["timing_radii"]:
        rad, S = make_inputs(dict(kind="random", shape=(1, H, W, 3), max_r=float(max_r)))
        rad, S = rad.to(device), S.to(device)
        a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()

        def fwd():
            with torch.no_grad():
                scatter_defocus(rad, S, gamma=2.0)

        def fwd_bwd():
            a.grad = b.grad = None
            scatter_defocus(a, b, gamma=2.0).sum().backward()

        reset_peak(device)
        row = dict(size=f"{W}x{H}", max_r=max_r, fwd_ms=median_ms(fwd, device, cfg["timing_repeats"]),
                   fwd_bwd_ms=median_ms(fwd_bwd, device, cfg["timing_repeats"]), peak_memory_mb=peak_mb(device))
        log(f"  {row['size']} max r {max_r:>2}: forward {row['fwd_ms']:.2f} ms, forward+backward "
            f"{row['fwd_bwd_ms']:.2f} ms")
        rows.append(row)
    return dict(device=device, dtype="float32", gamma=2.0, rows=rows)


def reset_peak(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()


def peak_mb(device: str) -> float:
    """CUDA: largest allocation since the last reset (MiB); CPU: the process's peak resident set (MiB)."""
    return peak_memory_mb(torch.device(device))


def _train(out: Path, overrides: list[str]) -> dict:
    """One run through the real training path (compose, train_run) into ``out``; metrics.json's content."""
    from dofnerf.config import compose
    from dofnerf.runs.run import train_run

    cfg = compose(overrides)
    return train_run(cfg, out)


def _rate(ms: Optional[float]) -> Optional[float]:
    return None if not ms else 1e3 / ms


def check_scene(cfg: dict, out: Path, log: Callable[[str], None]) -> list[str]:
    """Generate (once) the training scene of :func:`sizes` under ``<out>/scenes``; its overrides."""
    sc = cfg["scene"]
    folder, seconds = bench_scene(out / "scenes", "cards", sc["width"], sc["height"], sc["views"],
                                  aa_samples=sc["aa_samples"], lens_samples=sc["lens_samples"])
    if seconds:
        log(f"  generated {folder.name} in {seconds:.0f} s")
    return scene_overrides(folder)


def step_training(device: str, cfg: dict, log: Callable[[str], None], out: Path) -> dict:
    scene = check_scene(cfg, out, log)
    runs = {}
    for backbone in ("nerf", "grid"):
        for method in ("nerf", "dof"):
            reset_peak(device)
            overrides = [f"backbone={backbone}", f"method={method}", f"profile={cfg['train_profile']}",
                         f"trainer.accelerator={'gpu' if device.startswith('cuda') else 'cpu'}", "force=true",
                         f"threads={torch.get_num_threads()}", "trainer.enable_progress_bar=false",
                         *scene, *cfg["train_overrides"]]
            t0 = time.perf_counter()
            metrics = _train(out / "train" / f"{backbone}-{method}", overrides)
            t = metrics["timing_ms"]
            row = dict(
                backbone=backbone, method=method, overrides=overrides, steps=metrics["steps"],
                wall_seconds=time.perf_counter() - t0, train_seconds=metrics["train_seconds"],
                pretrain_step_ms=t.get("pretrain_step_ms"), joint_step_ms=t.get("joint_step_ms"),
                pretrain_steps_per_s=_rate(t.get("pretrain_step_ms")), joint_steps_per_s=_rate(t.get("joint_step_ms")),
                probe_with_scatter_ms=t.get("probe_with_scatter_ms"),
                probe_without_scatter_ms=t.get("probe_without_scatter_ms"),
                scatter_overhead_ratio=t.get("scatter_overhead_ratio"),
                render_seconds_per_image=metrics["render_seconds_per_image"],
                psnr=metrics["metrics"]["psnr"], peak_memory_mb=peak_mb(device), device=metrics["device"],
            )
            rate = row["joint_steps_per_s"] or row["pretrain_steps_per_s"]
            ratio = row["scatter_overhead_ratio"]
            log(f"  {backbone}/{method}: {rate or float('nan'):.1f} steps/s"
                f"{'' if ratio is None else f', scatter overhead {ratio:.3f}x'}, peak {row['peak_memory_mb']:.0f} MiB")
            runs[f"{backbone}_{method}"] = row
    overhead = {b: runs[f"{b}_dof"]["scatter_overhead_ratio"] for b in ("nerf", "grid")}
    return dict(profile=cfg["train_profile"], runs=runs, dof_overhead_ratio=overhead)


def step_amp(device: str, cfg: dict, log: Callable[[str], None], out: Path) -> dict:
    n = int(cfg["amp_steps"])
    overrides = ["backbone=nerf", "method=dof", f"profile={cfg['train_profile']}", "train.precision=bf16-mixed",
                 f"train.steps={n}", f"train.pretrain_steps={n // 2}", f"eval.curve_every={n}",
                 f"checkpoint.every_steps={n}", f"trainer.accelerator={'gpu' if device.startswith('cuda') else 'cpu'}",
                 "force=true", f"threads={torch.get_num_threads()}", "trainer.enable_progress_bar=false",
                 *check_scene(cfg, out, log)]
    reset_peak(device)
    metrics = _train(out / "train" / "amp", overrides)
    t = metrics["timing_ms"]
    psnr = metrics["metrics"]["psnr"]
    row = dict(precision="bf16-mixed", steps=metrics["steps"], pretrain_step_ms=t.get("pretrain_step_ms"),
               joint_step_ms=t.get("joint_step_ms"), psnr=psnr,
               finite=psnr is not None and math.isfinite(psnr), peak_memory_mb=peak_mb(device))
    log(f"  bf16-mixed: {row['steps']} steps, finite {row['finite']}")
    return row


# ---------------------------------------------------------------------------------------------- driver
def machine_facts(device: str) -> dict:
    facts = dict(torch=torch.__version__, cuda=torch.version.cuda, cpu=cpu_model(), threads=torch.get_num_threads(),
                 device=device, gpu=torch.cuda.get_device_name(0) if device.startswith("cuda") else None)
    return facts


def targets(result: dict, dry: bool) -> dict:
    """Each issue target: pass (True), fail (False) or null when it cannot be judged in this mode."""
    out = {}
    sc = result.get("scatter_correctness") or {}
    out["scatter_within_1e-5_relative"] = (sc.get("max_value_rel_err") <= VALUE_REL_TOL
                                           if sc.get("max_value_rel_err") is not None else None)
    timing = (result.get("scatter_timing") or {}).get("rows") or []
    r10 = next((r for r in timing if r["max_r"] == 10), None)
    out["scatter_504x378_r10_fwd_bwd_under_5ms"] = (
        None if dry or r10 is None else r10["fwd_bwd_ms"] <= SCATTER_FWD_BWD_TARGET_MS)
    overhead = (result.get("training") or {}).get("dof_overhead_ratio") or {}
    ratios = [v for v in overhead.values() if v is not None]
    out["dof_overhead_at_most_5_percent"] = None if dry or not ratios else max(ratios) <= DOF_OVERHEAD_TARGET
    amp = result.get("amp_step") or {}
    out["amp_step_finite"] = amp.get("finite")
    return out


def summary_markdown(result: dict) -> str:
    """The short Markdown summary next to the JSON."""
    m = result["machine"]
    lines = [f"# GPU check ({result['mode']}), {result['date']}", "",
             f"Device: {m['gpu'] or 'cpu'} ({m['cpu']}), torch {m['torch']}, CUDA {m['cuda']}. "
             f"Wall time {result['wall_seconds']:.0f} s.", ""]
    sc = result.get("scatter_correctness")
    if sc:
        lines += [f"Scatter float32 vs float64 reference: max value error {sc['max_value_rel_err']:.1e} "
                  f"(tolerance {sc['value_tolerance']:.0e}), max gradient error {sc['max_grad_rel_err']:.1e} "
                  f"(tolerance {sc['grad_tolerance']:.0e}): {'PASS' if sc['passed'] else 'FAIL'}", ""]
    st = result.get("scatter_timing")
    if st:
        lines += ["| size | max r | fwd ms | fwd+bwd ms | peak MiB |", "|---|---|---|---|---|"]
        lines += [f"| {r['size']} | {r['max_r']} | {r['fwd_ms']:.2f} | {r['fwd_bwd_ms']:.2f} | {r['peak_memory_mb']:.0f} |"
                  for r in st["rows"]]
        lines.append("")
    tr = result.get("training")
    if tr:
        lines += [f"Training, profile={tr['profile']}:", "",
                  "| backbone | method | pretrain steps/s | joint steps/s | scatter overhead | peak MiB |",
                  "|---|---|---|---|---|---|"]
        for r in tr["runs"].values():
            fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
            lines.append(f"| {r['backbone']} | {r['method']} | {fmt(r['pretrain_steps_per_s'], '.1f')} | "
                         f"{fmt(r['joint_steps_per_s'], '.1f')} | {fmt(r['scatter_overhead_ratio'], '.3f')} | "
                         f"{r['peak_memory_mb']:.0f} |")
        lines.append("")
    amp = result.get("amp_step")
    if amp:
        lines += [f"AMP ({amp['precision']}): {amp['steps']} steps, loss finite: {amp['finite']}", ""]
    lines.append(f"Peak memory: {result['peak_memory_mb'] or 0:.0f} MiB")
    lines += ["", "Targets: " + ", ".join(f"{k} {'-' if v is None else ('PASS' if v else 'FAIL')}"
                                          for k, v in result["targets"].items())]
    for step, err in result["errors"].items():
        lines.append(f"- step {step} failed: {err.splitlines()[-1]}")
    return "\n".join(lines) + "\n"


def run_check(out: Path, dry: bool, log: Callable[[str], None] = print) -> dict:
    """Run every step, write ``gpu_check.json`` and ``gpu_check.md`` into ``out``; return the result."""
    device = "cpu" if dry else "cuda"
    cfg = sizes(dry)
    started = time.perf_counter()
    result: dict = dict(schema=SCHEMA_VERSION, mode="dry" if dry else "gpu",
                        date=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                        machine=machine_facts(device), sizes=cfg, time_budget_seconds=TIME_BUDGET_S,
                        step_seconds={}, errors={})
    steps = [("scatter_correctness", lambda: step_scatter_correctness(device, cfg, log)),
             ("scatter_timing", lambda: step_scatter_timing(device, cfg, log)),
             ("training", lambda: step_training(device, cfg, log, out)),
             ("amp_step", lambda: step_amp(device, cfg, log, out))]
    for name, fn in steps:
        log(f"[{time.perf_counter() - started:5.0f} s] {name}")
        t0 = time.perf_counter()
        try:
            result[name] = fn()
        except Exception:  # noqa: BLE001 - a failing step is the finding; record it, run the others
            result[name] = None
            result["errors"][name] = traceback.format_exc()
            log(f"  {name} FAILED: {traceback.format_exc().splitlines()[-1]}")
        result["step_seconds"][name] = time.perf_counter() - t0
        atomic_write_json(out / "gpu_check.json", {**result, "complete": False})  # a killed check keeps its steps
    peaks = [r["peak_memory_mb"] for r in (result.get("scatter_timing") or {}).get("rows", [])]
    peaks += [r["peak_memory_mb"] for r in ((result.get("training") or {}).get("runs") or {}).values()]
    peaks += [(result.get("amp_step") or {}).get("peak_memory_mb")]
    peaks = [p for p in peaks if p is not None]
    result["peak_memory_mb"] = max(peaks) if peaks else None
    result["peak_memory_kind"] = "cpu_peak_rss" if dry else "cuda_max_memory_allocated"
    result["targets"] = targets(result, dry)
    result["wall_seconds"] = time.perf_counter() - started
    result["complete"] = True
    atomic_write_json(out / "gpu_check.json", result)
    atomic_write_text(out / "gpu_check.md", summary_markdown(result))
    log(f"wrote {out / 'gpu_check.json'} and {out / 'gpu_check.md'} ({result['wall_seconds']:.0f} s)")
    return result


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dry", action="store_true", help="every step at a tiny size on the CPU (tests the script)")
    parser.add_argument("--out", default=None, help="output folder (default runs/gpu-check or runs/gpu-check-dry)")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    args = parser.parse_args(argv)
    if not args.dry and not torch.cuda.is_available():
        print("error: no CUDA device is available (torch.cuda.is_available() is False, torch "
              f"{torch.__version__}, CUDA build {torch.version.cuda}); run on a GPU machine, or pass --dry for "
              "the CPU dry run", file=sys.stderr)
        return NO_DEVICE_EXIT
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out or ("runs/gpu-check-dry" if args.dry else "runs/gpu-check"))
    result = run_check(out, args.dry)
    return 1 if result["errors"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
