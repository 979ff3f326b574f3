"""The main job (``make run``): NeRF and DoF-NeRF on the built-in default scene, then a small table.

    python -m dofnerf.cli.main_job [extra dofnerf-train overrides...]

Trains the baseline (method=nerf) and DoF-NeRF (method=dof) with profile=cpu (a few minutes each on
2 CPU cores), one after the other, each in its own ``dofnerf-train`` process, and prints all-in-focus
PSNR / SSIM / LPIPS of both, the DoF-NeRF gain and where the renders are. Finished runs are not
trained again (their metrics.json is reused).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

from dofnerf.config import compose
from dofnerf.runs.record import MetricsRecord

METHODS = ("nerf", "dof")


def _fmt(value: Optional[float], digits: int) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def psnr_gain(results: dict[str, MetricsRecord]) -> float:
    """DoF-NeRF's all-in-focus PSNR minus NeRF's (dB)."""
    return results["dof"].metrics.psnr - results["nerf"].metrics.psnr


def run(extra: list[str]) -> int:
    started = time.perf_counter()
    if not any(e.startswith("profile=") for e in extra):
        extra = ["profile=cpu", *extra]
    for method in METHODS:
        cmd = [sys.executable, "-m", "dofnerf.cli.train", f"method={method}", *extra]
        print(f"\n=== {method}: {' '.join(cmd[1:])}", flush=True)
        proc = subprocess.run(cmd + ["hydra/job_logging=disabled"], text=True, capture_output=False)
        if proc.returncode != 0:
            print(f"error: training {method} failed (exit {proc.returncode})", file=sys.stderr)
            return proc.returncode
    print(f"\nDoF-NeRF vs NeRF, all-in-focus test views (total {time.perf_counter() - started:.0f} s)")
    print(f"{'method':<10} {'PSNR':>8} {'SSIM':>7} {'LPIPS':>7} {'train s':>8}  renders")
    results = {}
    for method in METHODS:
        # the run folder of each method: a dry compose with the same overrides
        run_dir = Path(compose([f"method={method}", *extra]).hydra.run.dir)
        record = MetricsRecord.read(run_dir)
        results[method] = record
        m = record.metrics
        print(
            f"{method:<10} {_fmt(m.psnr, 3):>8} {_fmt(m.ssim, 4):>7} {_fmt(m.lpips, 4):>7} "
            f"{record.train_seconds:>8.0f}  {run_dir / 'renders'}"
        )
    print(f"DoF-NeRF gain: {psnr_gain(results):+.3f} dB PSNR")
    summary = (results["dof"].lens or {}).get("summary") or {}
    if summary.get("K_mean_rel_error") is not None:
        print(
            f"learned lens: mean |K - K_true| / K_true = {summary['K_mean_rel_error']:.1%}; "
            f"foreground-focused images nearer than background-focused: {summary.get('focus_order_ok')}"
        )
    if results["nerf"].metrics.lpips is None:
        print(f"LPIPS: {results['nerf'].metrics.lpips_note}")
    return 0


def main() -> None:
    sys.exit(run(sys.argv[1:]))


if __name__ == "__main__":
    main()
