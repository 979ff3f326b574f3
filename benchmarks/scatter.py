"""Benchmark of ``scatter_defocus`` (not a test): ``python -m benchmarks.scatter [--quick] [--device]
[--backend]``.

Prints a markdown table per backend (``--backend both``, the default on the CPU: the torch path and the
compiled kernel of ``scatter_native.c``; CUDA has the torch path only): for patches 32^2, 48^2, 64^2 and full images 128x96 and 504x378 (W x H), at max
radius 2, 5, 10 and 20 px: forward and forward+backward time (float32), visits per second (a visit is
one (target, offset) pair the gather evaluates: B H W times the number of offsets looped, clipped to the
image), the FLOP floor (25 FLOP per forward visit) as achieved GFLOP/s, and the speed-up over the float64
reference of Algorithm 1 (``scatter_defocus_reference``; only where it is affordable). Then the two
targets with PASS/FAIL:

1. float32 forward+backward of a 48x48 patch at max radius 8 at least 3x faster than a per-offset
   vectorised float64 NumPy implementation of the forward alone (:func:`numpy_forward`, below);
2. 504x378 at max radius 10, forward within 1 s.

Inputs: B = 1, C = 3, radiance uniform in [0, 1], defocus uniform in [-max, max] with one pixel at
exactly +max (so the reach is floor(max) + 1), gamma = 2, round aperture. Uses 2 torch threads (the CI
machine has 2 cores); run it under ``flock /tmp/dofnerf-cpu.lock`` on a shared machine.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import time

import numpy as np
import torch

from dofnerf.ops.scatter import SCATTER_BACKENDS, scatter_defocus, scatter_reach
from dofnerf.ops.scatter_native import native_available, native_status
from dofnerf.ops.scatter_reference import scatter_defocus_reference

SIZES = [(32, 32), (48, 48), (64, 64), (128, 96), (504, 378)]  # (W, H)
RADII = [2, 5, 10, 20]
FLOP_PER_VISIT = 25
REFERENCE_MAX_PIXELS = 128 * 96
"""The float64 reference is a python loop over source pixels; above this many it is skipped."""


def numpy_forward(radiance: np.ndarray, defocus: np.ndarray, gamma: float) -> np.ndarray:
    """Algorithm 1 forward in float64 NumPy, vectorised per offset (the baseline of target 1).

    radiance (B, H, W, C), defocus (B, H, W). For each offset (dy, dx) in [-R, R]^2 (R = floor(max r) + 1,
    clipped to the image) the shifted sources are weighted and accumulated into the target slices.
    """
    B, H, W, C = radiance.shape
    lin = radiance**gamma
    r = np.abs(defocus)
    half = np.floor(r) + 1
    R = int(np.floor(r.max())) + 1
    num = np.zeros_like(lin)
    den = np.zeros_like(r)
    for dy in range(-min(R, H - 1), min(R, H - 1) + 1):
        for dx in range(-min(R, W - 1), min(R, W - 1) + 1):
            ty, tx = slice(max(0, dy), H + min(0, dy)), slice(max(0, dx), W + min(0, dx))
            sy, sx = slice(max(0, -dy), H + min(0, -dy)), slice(max(0, -dx), W + min(0, -dx))
            rs = r[:, sy, sx]
            w = (0.5 + 0.5 * np.tanh(4.0 * (rs - math.hypot(dx, dy)))) / (rs * rs + 0.2)
            w *= half[:, sy, sx] >= max(abs(dx), abs(dy))
            den[:, ty, tx] += w
            num[:, ty, tx] += w[..., None] * lin[:, sy, sx]
    return (num / den[..., None]) ** (1.0 / gamma)


def _inputs(W: int, H: int, max_r: float, device: str, dtype=torch.float32, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    rad = torch.rand(1, H, W, 3, generator=g, dtype=torch.float64)
    S = (torch.rand(1, H, W, generator=g, dtype=torch.float64) * 2 - 1) * max_r
    S[0, H // 2, W // 2] = max_r
    return rad.to(device=device, dtype=dtype), S.to(device=device, dtype=dtype)


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _time(fn, device: str, repeats: int, min_total_s: float = 0.0) -> float:
    """Median wall time of fn() in seconds after one warm-up call."""
    fn()
    _sync(device)
    times = []
    start = time.perf_counter()
    while len(times) < repeats or (time.perf_counter() - start < min_total_s and len(times) < 50):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _offsets(H: int, W: int, reach: int) -> int:
    return (2 * min(reach, H - 1) + 1) * (2 * min(reach, W - 1) + 1)


def bench_case(W: int, H: int, max_r: float, device: str, repeats: int, with_reference: bool,
               backend: str = "auto") -> dict:
    rad, S = _inputs(W, H, max_r, device)
    reach = scatter_reach(S)
    visits = H * W * _offsets(H, W, reach)

    def fwd():
        with torch.no_grad():
            scatter_defocus(rad, S, gamma=2, backend=backend)

    a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()

    def fwd_bwd():
        a.grad = b.grad = None
        scatter_defocus(a, b, gamma=2, backend=backend).sum().backward()

    t_f = _time(fwd, device, repeats, min_total_s=0.3)
    t_fb = _time(fwd_bwd, device, repeats, min_total_s=0.3)
    row = dict(size=f"{W}x{H}", max_r=max_r, reach=reach, visits=visits, fwd=t_f, fwd_bwd=t_fb)
    if with_reference:
        rad64, S64 = rad.double().cpu(), S.double().cpu()
        t0 = time.perf_counter()
        scatter_defocus_reference(rad64, S64, gamma=2)
        row["ref"] = time.perf_counter() - t0
    return row


def _fmt_row(row: dict) -> str:
    ref = row.get("ref")
    ref_s = f"{ref * 1e3:.0f} | {ref / row['fwd']:.0f}x" if ref is not None else "skipped | -"
    return (
        f"| {row['size']} | {row['max_r']:g} | {row['reach']} | {row['visits'] / 1e6:.2f} | "
        f"{row['fwd'] * 1e3:.2f} | {row['fwd_bwd'] * 1e3:.2f} | {row['visits'] / row['fwd'] / 1e6:.0f} | "
        f"{FLOP_PER_VISIT * row['visits'] / row['fwd'] / 1e9:.2f} | {ref_s} |"
    )


def run_table(device: str, quick: bool, backend: str = "auto") -> None:
    repeats = 2 if quick else 5
    print(f"\n### {device} float32, backend {backend} (gamma 2, round kernel, B=1, C=3)\n")
    print(
        "| size WxH | max r | R | Mvisits | fwd ms | fwd+bwd ms | Mvisits/s | GFLOP/s (25/visit) | "
        "ref f64 ms | ref/fwd |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    sizes = SIZES if not quick else [(32, 32), (48, 48), (128, 96), (504, 378)]
    radii = RADII if not quick else [2, 10]
    for W, H in sizes:
        for max_r in radii:
            with_ref = device == "cpu" and W * H <= REFERENCE_MAX_PIXELS and not (quick and W * H > 64 * 64)
            row = bench_case(W, H, max_r, device, repeats, with_ref, backend)
            print(_fmt_row(row), flush=True)
    print(
        f"\nref f64 = scatter_defocus_reference (python loop over source pixels), timed once; skipped above "
        f"{REFERENCE_MAX_PIXELS} pixels{' (and above 64x64 with --quick)' if quick else ''} as unaffordable."
    )


def run_targets(device: str, backend: str = "auto") -> bool:
    print(f"\n### Targets, {device}, backend {backend}\n")
    ok = True
    rad, S = _inputs(48, 48, 8.0, device)
    a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()

    def fwd_bwd():
        a.grad = b.grad = None
        scatter_defocus(a, b, gamma=2, backend=backend).sum().backward()

    t_ours = _time(fwd_bwd, device, 10, min_total_s=1.0)
    rad_np, S_np = rad.double().cpu().numpy(), S.double().cpu().numpy()
    t_np = _time(lambda: numpy_forward(rad_np, S_np, 2.0), "cpu", 5, min_total_s=1.0)
    ref = scatter_defocus_reference(rad.cpu(), S.cpu(), gamma=2).numpy()
    np_err = float(np.abs(numpy_forward(rad_np, S_np, 2.0) - ref).max())
    speedup = t_np / t_ours
    passed = speedup >= 3.0
    ok &= passed
    print(
        f"- 48x48, max r 8: float32 fwd+bwd {t_ours * 1e3:.2f} ms vs NumPy float64 per-offset forward "
        f"{t_np * 1e3:.2f} ms (max |numpy - reference| = {np_err:.1e}): {speedup:.1f}x "
        f"(target >= 3x) {'PASS' if passed else 'FAIL'}"
    )
    rad, S = _inputs(504, 378, 10.0, device)

    def fwd():
        with torch.no_grad():
            scatter_defocus(rad, S, gamma=2, backend=backend)

    t_full = _time(fwd, device, 3)
    passed = t_full <= 1.0
    ok &= passed
    print(f"- 504x378, max r 10: float32 forward {t_full:.3f} s (target <= 1 s) {'PASS' if passed else 'FAIL'}")
    return ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes, radii and repeats")
    parser.add_argument(
        "--device",
        default="auto",
        help="cpu, cuda, or auto (cpu, plus cuda when available; default)",
    )
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--backend", default="both",
                        help="torch, native, auto, or both (torch and native on the CPU; default)")
    args = parser.parse_args(argv)
    if args.backend not in ("both", *SCATTER_BACKENDS):
        parser.error(f"--backend must be both or one of {', '.join(SCATTER_BACKENDS)}, got {args.backend!r}")
    if args.backend == "native" and not native_available():
        parser.error(f"--backend native: {native_status()}")
    torch.set_num_threads(args.threads)
    if args.device == "auto":
        devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    elif args.device in ("cpu", "cuda"):
        if args.device == "cuda" and not torch.cuda.is_available():
            parser.error("--device cuda: no CUDA device available")
        devices = [args.device]
    else:
        parser.error(f"--device must be cpu, cuda or auto, got {args.device!r}")
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            names = [ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    print(f"# scatter_defocus benchmark: torch {torch.__version__}, {args.threads} threads, CPU {cpu}")
    if "cuda" in devices:
        print(f"# CUDA device: {torch.cuda.get_device_name(0)}")
    print(f"# native kernel: {native_status()}")
    ok = True
    for device in devices:
        if args.backend != "both":
            backends = [args.backend]
        elif device == "cpu" and native_available():
            backends = ["torch", "native"]
        else:
            backends = ["torch"]
        for backend in backends:
            run_table(device, args.quick, backend)
            ok &= run_targets(device, backend)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
