"""Speed against error of the backbones, measured in one invocation.

    python -m benchmarks.backbones [--out DIR] [--backbones nerf,grid] [--methods nerf,dof] [-- overrides]

Trains every (backbone, method) pair on the built-in default scene with ``profile=cpu`` (one after the
other, so they do not share the CPU), then prints for each run: final all-in-focus PSNR over all test
views, training wall time, field evaluations per ray, ms per step, and from the speed-vs-error curves
(mean PSNR over all test views against training wall time, evaluation excluded) the time each backbone
needs to reach the reference backbone's final PSNR. Finished runs in ``--out`` are reused, so an interrupted benchmark
continues. Record the printout in docs/benchmarks.md with the machine.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Optional


def time_to_reach(curve: list[dict], target_psnr: float) -> Optional[float]:
    """First training wall time (s) at which the curve reaches ``target_psnr`` (None if never)."""
    for point in curve:
        if point.get("psnr") is not None and point["psnr"] >= target_psnr:
            return float(point["wall_seconds"])
    return None


#: ``eval.curve_views`` of the benchmark runs: more than any scene's test views, so that every curve point
#: is the mean over *all* test views and the curve's last point is the run's final all-in-focus PSNR
#: (the curve callback takes the first ``curve_views`` test views).
CURVE_ALL_TEST_VIEWS = 10_000


def run_pair(out: Path, backbone: str, method: str, overrides: list[str]) -> dict:
    cmd = [
        sys.executable, "-m", "dofnerf.cli.train", f"backbone={backbone}", f"method={method}", "profile=cpu",
        f"output_root={out}", "hydra/job_logging=disabled", f"eval.curve_views={CURVE_ALL_TEST_VIEWS}", *overrides,
    ]
    print("$", " ".join(cmd[2:]), flush=True)
    proc = subprocess.run(cmd)
    if proc.returncode != 0:
        raise SystemExit(f"error: {backbone}/{method} failed (exit {proc.returncode})")
    found = sorted(out.glob(f"*/{method}-{backbone}-*/metrics.json"))
    if not found:
        raise SystemExit(f"error: no metrics.json for {backbone}/{method} under {out}")
    return json.loads(found[-1].read_text())


def main(argv: Optional[list[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/bench-backbones")
    parser.add_argument("--backbones", default="nerf,grid")
    parser.add_argument("--methods", default="nerf,dof")
    parser.add_argument("overrides", nargs="*", help="extra dofnerf-train overrides")
    args = parser.parse_args(argv)
    out = Path(args.out)
    backbones = args.backbones.split(",")
    methods = args.methods.split(",")
    results = {(b, m): run_pair(out, b, m, args.overrides) for b in backbones for m in methods}

    ref_b = backbones[0]
    print(f"\n{'backbone':<8} {'method':<6} {'PSNR':>7} {'train s':>8} {'evals/ray':>9} {'ms/step':>8}  time to {ref_b}'s final PSNR")
    for m in methods:
        ref_curve = results[(ref_b, m)]["curve"]
        target = ref_curve[-1]["psnr"] if ref_curve else None
        for b in backbones:
            r = results[(b, m)]
            t = r["timing_ms"]
            steps = [v for k, v in t.items() if k.endswith("_step_ms") and v is not None]
            reach = time_to_reach(r["curve"], target) if target is not None else None
            ratio = f" ({reach / results[(ref_b, m)]['train_seconds']:.3f} of {ref_b}'s total)" if reach is not None else ""
            print(
                f"{b:<8} {m:<6} {r['metrics']['psnr']:>7.3f} {r['train_seconds']:>8.0f} "
                f"{(r['field_evals_per_ray'] or 0):>9.1f} {sum(steps) / max(len(steps), 1):>8.1f}  "
                f"{'never' if reach is None else f'{reach:.0f} s'}{ratio}"
            )
    for b in backbones:
        if (b, "nerf") in results and (b, "dof") in results:
            gain = results[(b, "dof")]["metrics"]["psnr"] - results[(b, "nerf")]["metrics"]["psnr"]
            print(f"DoF gain on {b}: {gain:+.3f} dB")
    print(f"device: {next(iter(results.values()))['device']}")


if __name__ == "__main__":
    main()
