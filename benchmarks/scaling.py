"""How the cost grows with image size and view count: ``python -m benchmarks.scaling [--quick] [options]``.

Trains every (backbone, method) pair (default: grid and NeRF, with and without DoF) on the built-in
``cards`` scene generated at each of ``--sizes`` (``--size-views`` views) and with each of ``--views``
views (at ``--views-size``), one run after the other (``dofnerf-train`` subprocesses, so that each
run's peak memory is its own), then writes ``<out>/scaling.json``, ``<out>/scaling.md`` (the table and
the fitted exponents) and, when matplotlib is installed, ``<out>/scaling.png`` (log-log plots of each
cost against pixels). Per run:

- ``pretrain_ms_per_step``, ``joint_ms_per_step``: median step times of the two phases (``timing_ms``);
- ``seconds_to_plateau``: training seconds (evaluation excluded) until the curve of mean test PSNR first
  comes within :data:`PLATEAU_DB` of the run's final PSNR;
- ``peak_memory_mb``: the run's peak resident memory (CPU) or largest CUDA allocation;
- ``lens_search_seconds``: the lens search at the phase switch (DoF runs);
- ``render_seconds_per_image``: one all-in-focus test image at full size.

For every cost and (backbone, method) the exponent ``b`` of ``cost ~ pixels^b`` is the least-squares
slope in log-log over the sizes (and of ``cost ~ views^b`` over the view counts). The scenes are
rendered with ``--aa-samples`` / ``--lens-samples`` Monte-Carlo rays per pixel (few by default: the
costs do not depend on image noise; see :mod:`benchmarks.bench_scenes`) and cached in ``<out>/scenes``;
finished runs in ``<out>/runs`` are reused, so an interrupted benchmark continues.

``--repeats N`` trains every cell N times (``seed=0 .. N-1``): one run's median step time moves by up to a
quarter between processes on a shared 2-core machine, so a size effect of that order needs repeats to
be told from noise. With repeats the table lists every run, the exponents are fitted to the median over
the repeats, and two more tables give, per cost, how much the medians vary across sizes
(:func:`size_variation`, the "independent of image size within 20%" check) and how much the repeats of
one cell spread (:func:`repeat_spread`, the noise it is read against).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

from benchmarks.bench_scenes import bench_scene, scene_key, scene_overrides
from dofnerf.io import atomic_write, atomic_write_json, atomic_write_text

#: "Plateau": the run's PSNR curve within this many dB of its final PSNR (the issue's 0.3 dB).
PLATEAU_DB = 0.3
#: ``eval.curve_views`` of the runs: more than any scene's test views, so every curve point is the mean
#: over all test views (as in benchmarks.backbones).
CURVE_ALL_TEST_VIEWS = 10_000
#: The per-step costs whose variation across sizes and spread across repeats are tabulated.
STEP_COSTS = ("pretrain_ms_per_step", "joint_ms_per_step")
#: The costs that get a fitted exponent, with their axis labels.
COSTS = {
    "pretrain_ms_per_step": "ms per pretrain step",
    "joint_ms_per_step": "ms per joint step",
    "seconds_to_plateau": f"s to within {PLATEAU_DB} dB of final",
    "peak_memory_mb": "peak memory (MiB)",
    "lens_search_seconds": "lens search (s)",
    "render_seconds_per_image": "s per rendered test image",
}
#: Default run lengths per backbone (``train.steps``, ``train.pretrain_steps``) for the measurement on
#: 2 cores: shorter than profile=cpu (the costs per step do not depend on the length; the plateau time
#: is that of these lengths, stated with the figures).
DEFAULT_STEPS = {"grid": (600, 300), "nerf": (600, 300)}


def parse_pairs(text: str) -> list[tuple[str, str]]:
    """``"grid/dof,nerf/dof"`` -> [("grid", "dof"), ("nerf", "dof")]; SystemExit naming the value otherwise."""
    pairs = []
    for item in text.split(","):
        parts = item.strip().split("/")
        if len(parts) != 2 or not all(parts):
            raise SystemExit(f"error: pair {item!r}: expected BACKBONE/METHOD, e.g. grid/dof")
        pairs.append((parts[0], parts[1]))
    return pairs


def parse_size(text: str) -> tuple[int, int]:
    """``"504x378"`` -> (504, 378); SystemExit naming the value otherwise."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"error: size {text!r}: expected WIDTHxHEIGHT, e.g. 504x378") from None
    if w < 1 or h < 1:
        raise SystemExit(f"error: size {text!r}: width and height must be positive")
    return w, h


def seconds_to_within(curve: list[dict], final_psnr: Optional[float], tolerance_db: float = PLATEAU_DB) -> Optional[float]:
    """Training seconds of the first curve point whose PSNR is within ``tolerance_db`` of
    ``final_psnr`` (None when there is no final PSNR or no such point)."""
    if final_psnr is None or not math.isfinite(final_psnr):
        return None
    for point in curve:
        psnr = point.get("psnr")
        if psnr is not None and math.isfinite(psnr) and psnr >= final_psnr - tolerance_db:
            return float(point["wall_seconds"])
    return None


def fit_exponent(xs: list[float], ys: list[Optional[float]]) -> Optional[float]:
    """Least-squares slope of log(y) against log(x) over the points with positive x and y; None with
    fewer than two distinct x."""
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if y is not None and x > 0 and y > 0]
    if len({p[0] for p in pts}) < 2:
        return None
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx


def row_from_metrics(metrics: dict, *, backbone: str, method: str, width: int, height: int, views: int) -> dict:
    """One table row from a run's metrics.json content."""
    t = metrics.get("timing_ms") or {}
    final = (metrics.get("metrics") or {}).get("psnr")
    return dict(
        backbone=backbone, method=method, width=width, height=height, pixels=width * height, views=views,
        steps=metrics.get("steps"), psnr=final, train_seconds=metrics.get("train_seconds"),
        pretrain_ms_per_step=t.get("pretrain_step_ms"), joint_ms_per_step=t.get("joint_step_ms"),
        seconds_to_plateau=seconds_to_within(metrics.get("curve") or [], final),
        peak_memory_mb=metrics.get("peak_memory_mb"),
        lens_search_seconds=metrics.get("lens_search_seconds"),
        render_seconds_per_image=metrics.get("render_seconds_per_image"),
        scatter_overhead_ratio=t.get("scatter_overhead_ratio"), device=metrics.get("device"),
        run_dir=(metrics.get("identity") or {}).get("run_dir"),
    )


def _cells(rows: list[dict]) -> dict[tuple, list[dict]]:
    """The runs grouped by cell (backbone, method, width, height, views, series), in first-seen order."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["backbone"], r["method"], r["width"], r["height"], r["views"], r["series"]), []).append(r)
    return groups


def median_rows(rows: list[dict]) -> list[dict]:
    """One row per cell (backbone, method, size, views, series): every cost and the PSNR is the median
    over the cell's repeats (None where no repeat has a value), ``repeats`` how many runs it has; in
    the order the cells first appear."""
    out = []
    for members in _cells(rows).values():
        row = {k: v for k, v in members[0].items() if k not in ("repeat", "run_dir")}
        for key in (*COSTS, "psnr", "train_seconds"):
            values = [m[key] for m in members if m.get(key) is not None]
            row[key] = statistics.median(values) if values else None
        row["repeats"] = len(members)
        out.append(row)
    return out


def size_variation(cell_rows: list[dict]) -> dict:
    """{"<backbone>/<method>": {cost: max / min - 1}} of each per-step cost over the sizes of the size
    series (one value per size: pass :func:`median_rows`); None with fewer than two sizes."""
    out = {}
    for key in sorted({(r["backbone"], r["method"]) for r in cell_rows}):
        sel = [r for r in cell_rows if (r["backbone"], r["method"]) == key]
        out[f"{key[0]}/{key[1]}"] = {}
        for cost in STEP_COSTS:
            values = [r[cost] for r in sel if r.get(cost)]
            out[f"{key[0]}/{key[1]}"][cost] = max(values) / min(values) - 1.0 if len(values) >= 2 else None
    return out


def repeat_spread(rows: list[dict]) -> dict:
    """{"<backbone>/<method> <W>x<H> <views>": {cost: (max - min) / median}} of each per-step cost over
    the repeats of one cell; None with fewer than two repeats."""
    out = {}
    for (backbone, method, w, h, views, _), members in _cells(rows).items():
        spread = {}
        for cost in STEP_COSTS:
            values = [m[cost] for m in members if m.get(cost)]
            spread[cost] = (max(values) - min(values)) / statistics.median(values) if len(values) >= 2 else None
        out[f"{backbone}/{method} {w}x{h} {views}"] = spread
    return out


def variation_markdown(title: str, table: dict) -> list[str]:
    lines = [title, "", "| | " + " | ".join(STEP_COSTS) + " |", "|---" * (len(STEP_COSTS) + 1) + "|"]
    for key, values in table.items():
        lines.append(f"| {key} | " + " | ".join("-" if values[c] is None else f"{100 * values[c]:.0f}%"
                                                for c in STEP_COSTS) + " |")
    return lines


def exponents(rows: list[dict], axis: str) -> dict:
    """{"<backbone>/<method>": {cost: exponent}} of each cost against ``axis`` (``pixels`` or ``views``)."""
    out = {}
    for key in sorted({(r["backbone"], r["method"]) for r in rows}):
        sel = sorted((r for r in rows if (r["backbone"], r["method"]) == key), key=lambda r: r[axis])
        out[f"{key[0]}/{key[1]}"] = {c: fit_exponent([r[axis] for r in sel], [r[c] for r in sel]) for c in COSTS}
    return out


def _f(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def table_markdown(rows: list[dict], column: Optional[str] = None) -> list[str]:
    """The runs (or cells) as a Markdown table; ``column`` ("repeat" or "repeats") adds that field."""
    extra = f" {column} |" if column else ""
    lines = ["| backbone | method | size | views |" + extra + " steps | PSNR dB | pretrain ms/step | joint ms/step | "
             f"s to final-{PLATEAU_DB} dB | peak MiB | lens search s | s / test image |",
             "|---|---|---|---|" + ("---|" if column else "") + "---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['backbone']} | {r['method']} | {r['width']}x{r['height']} | {r['views']} |"
            + (f" {r.get(column)} |" if column else "") + f" {r['steps']} | "
            f"{_f(r['psnr'], '.2f')} | {_f(r['pretrain_ms_per_step'], '.1f')} | {_f(r['joint_ms_per_step'], '.1f')} | "
            f"{_f(r['seconds_to_plateau'], '.1f')} | {_f(r['peak_memory_mb'], '.0f')} | "
            f"{_f(r['lens_search_seconds'], '.2f')} | {_f(r['render_seconds_per_image'], '.2f')} |")
    return lines


def exponent_markdown(fits: dict, axis: str) -> list[str]:
    lines = [f"| backbone/method | " + " | ".join(COSTS) + " |", "|---" * (len(COSTS) + 1) + "|"]
    for key, values in fits.items():
        lines.append(f"| {key} | " + " | ".join(_f(values[c], '.2f') for c in COSTS) + " |")
    return [f"Exponent b of cost ~ {axis}^b (least squares in log-log):", ""] + lines


def write_plot(path: Path, rows: list[dict]) -> Optional[str]:
    """Log-log plots of each cost against pixels (one line per backbone/method); None when written, else
    why not (matplotlib missing, nothing to plot)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.ticker import NullFormatter
    except ImportError:
        return "matplotlib is not installed (pip install matplotlib)"
    costs = [c for c in COSTS if any(r[c] for r in rows)]
    if not costs or len({r["pixels"] for r in rows}) < 2:
        return "fewer than two sizes measured"
    fig, axes = plt.subplots(2, math.ceil(len(costs) / 2), figsize=(4.2 * math.ceil(len(costs) / 2), 7), squeeze=False)
    for ax, cost in zip(axes.flat, costs):
        for key in sorted({(r["backbone"], r["method"]) for r in rows}):
            sel = sorted((r for r in rows if (r["backbone"], r["method"]) == key and r[cost]), key=lambda r: r["pixels"])
            if sel:
                b = fit_exponent([r["pixels"] for r in sel], [r[cost] for r in sel])
                ax.loglog([r["pixels"] for r in sel], [r[cost] for r in sel], "o-",
                          label=f"{key[0]}/{key[1]}" + ("" if b is None else f" (b={b:.2f})"))
        ax.xaxis.set_minor_formatter(NullFormatter())  # decade labels only (minor ones overlap)
        ax.set_xlabel("pixels per image")
        ax.set_title(COSTS[cost], fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(costs):]:
        ax.axis("off")
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
    return None


def run_cell(out: Path, folder: Path, backbone: str, method: str, profile: str, steps: Optional[tuple[int, int]],
             threads: int, overrides: list[str], curve_points: int = 6, seed: int = 0) -> dict:
    """Train one (scene, backbone, method) cell with dofnerf-train, training seed ``seed`` (reusing a
    finished run); its metrics."""
    root = out / "runs"
    cmd = [sys.executable, "-m", "dofnerf.cli.train", f"backbone={backbone}", f"method={method}", f"profile={profile}",
           f"output_root={root}", "hydra/job_logging=disabled", "hydra/hydra_logging=disabled",
           f"eval.curve_views={CURVE_ALL_TEST_VIEWS}", f"threads={threads}", "trainer.enable_progress_bar=false",
           f"seed={seed}", *scene_overrides(folder)]
    if steps is not None:
        total, pretrain = steps
        cmd += [f"train.steps={total}", f"train.pretrain_steps={pretrain}", f"train.lr_decay_steps={total}",
                f"eval.curve_every={max(1, total // max(1, curve_points))}", f"checkpoint.every_steps={total}"]
    cmd += overrides
    print("$", " ".join(cmd[2:]), flush=True)
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    done = [ln for ln in proc.stdout.splitlines() if ln.startswith(("done:", "error:", "lens init:"))]
    print("\n".join(f"  {ln}" for ln in done), flush=True)
    if proc.returncode != 0:
        raise SystemExit(f"error: {backbone}/{method} on {folder.name} failed (exit {proc.returncode}):\n"
                         + proc.stdout[-2000:])
    run_dir = next((ln.rsplit("-> ", 1)[1].strip() for ln in done if ln.startswith("done:")), None)
    found = [Path(run_dir) / "metrics.json"] if run_dir else []
    found = [p for p in found if p.is_file()] or sorted(
        root.glob(f"*-{folder.name}/{method}-{backbone}-*-s{seed}[-_]*/metrics.json"), key=lambda p: p.stat().st_mtime)
    if not found:
        raise SystemExit(f"error: no metrics.json for {backbone}/{method} on {folder.name} under {root}")
    return json.loads(found[-1].read_text())


def cell_pairs(series: str, size_pairs: list, view_pairs: list) -> list[tuple[str, str, str]]:
    """(backbone, method, series label) of the runs a cell of ``series`` needs: a pair belongs to the
    size series, the view series or both, depending on the cell and the pair lists."""
    out = []
    for backbone, method in dict.fromkeys(size_pairs + view_pairs):
        in_size = series in ("size", "both") and (backbone, method) in size_pairs
        in_views = series in ("views", "both") and (backbone, method) in view_pairs
        if in_size or in_views:
            out.append((backbone, method, "both" if in_size and in_views else ("size" if in_size else "views")))
    return out


def finished_metrics(root: Path, scene: str, backbone: str, method: str, seed: int = 0) -> Optional[dict]:
    """The newest finished run of (backbone, method) with training seed ``seed`` on benchmark scene
    ``scene`` under ``root``, or None."""
    found = sorted(root.glob(f"*-{scene}/{method}-{backbone}-*-s{seed}[-_]*/metrics.json"),
                   key=lambda p: p.stat().st_mtime)
    return json.loads(found[-1].read_text()) if found else None


def plan(args) -> list[tuple[int, int, int, str]]:
    """The (width, height, views, series) cells: the size series, then the view series (a cell in both
    is listed once, as ``both``)."""
    cells: dict[tuple[int, int, int], str] = {}
    for w, h in args.sizes:
        cells[(w, h, args.size_views)] = "size"
    vw, vh = args.views_size
    for v in args.views:
        cells[(vw, vh, v)] = "both" if (vw, vh, v) in cells else "views"
    return [(w, h, v, s) for (w, h, v), s in cells.items()]


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/bench-scaling")
    parser.add_argument("--sizes", default="128x96,256x192,504x378", help="image sizes WxH of the size series")
    parser.add_argument("--size-views", type=int, default=24, help="views of the size series")
    parser.add_argument("--views", default="12,24,48", help="view counts of the view series")
    parser.add_argument("--views-size", default="128x96", help="image size of the view series")
    parser.add_argument("--backbones", default="grid,nerf")
    parser.add_argument("--methods", default="nerf,dof")
    parser.add_argument("--pairs", default=None,
                        help="backbone/method pairs of the size series instead of backbones x methods, e.g. grid/dof,nerf/dof")
    parser.add_argument("--view-pairs", default=None, help="backbone/method pairs of the view series (default: as --pairs)")
    parser.add_argument("--curve-points", type=int, default=6,
                        help="PSNR curve points per run (each renders every test view; default 6)")
    parser.add_argument("--profile", default="cpu")
    parser.add_argument("--steps", default=None,
                        help="train.steps,train.pretrain_steps for every run (default: 600,300; 'profile' keeps the profile's)")
    parser.add_argument("--aa-samples", type=int, default=4, help="scene rays per all-in-focus pixel")
    parser.add_argument("--lens-samples", type=int, default=16, help="scene rays per blurred pixel")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run (default 1)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="runs per cell (seed=0..N-1); the exponents use the median over them (default 1)")
    parser.add_argument("--quick", action="store_true",
                        help="tiny sizes and profile=smoke (for tests): 32x24 and 48x36, 6 and 8 views")
    parser.add_argument("--collect-only", action="store_true",
                        help="train nothing: tabulate the finished runs under --out (missing cells are listed)")
    parser.add_argument("overrides", nargs="*", help="extra dofnerf-train overrides")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.size_views, args.views, args.views_size = "32x24,48x36", 8, "6,8", "32x24"
        args.profile, args.steps, args.aa_samples, args.lens_samples = "smoke", "profile", 1, 2
    if args.repeats < 1:
        raise SystemExit(f"error: --repeats {args.repeats}: expected a count >= 1")
    args.sizes = [parse_size(s) for s in args.sizes.split(",") if s]
    args.views_size = parse_size(args.views_size)
    try:
        args.views = [int(v) for v in args.views.split(",") if v]
    except ValueError:
        raise SystemExit(f"error: --views {args.views!r}: expected comma-separated integers") from None
    if args.steps is None:
        steps_of = dict(DEFAULT_STEPS)
    elif args.steps == "profile":
        steps_of = {}
    else:
        try:
            total, pretrain = (int(v) for v in args.steps.split(","))
        except ValueError:
            raise SystemExit(f"error: --steps {args.steps!r}: expected STEPS,PRETRAIN_STEPS or 'profile'") from None
        steps_of = {b: (total, pretrain) for b in ("grid", "nerf", *args.backbones.split(","))}
    size_pairs = parse_pairs(args.pairs) if args.pairs else [
        (b, m) for b in args.backbones.split(",") for m in args.methods.split(",")]
    view_pairs = parse_pairs(args.view_pairs) if args.view_pairs else size_pairs
    out = Path(args.out)
    started = time.perf_counter()
    rows, generation = [], {}
    cells = plan(args)
    missing = []
    for i, (w, h, v, series) in enumerate(cells):
        if args.collect_only:
            folder = out / "scenes" / scene_key("cards", w, h, v, args.aa_samples, args.lens_samples)
            for backbone, method, label in cell_pairs(series, size_pairs, view_pairs):
                for seed in range(args.repeats):
                    found = finished_metrics(out / "runs", folder.name, backbone, method, seed)
                    if found is None:
                        missing.append(f"{backbone}/{method} {w}x{h} {v} views"
                                       + (f" seed {seed}" if args.repeats > 1 else ""))
                        continue
                    rows.append({**row_from_metrics(found, backbone=backbone, method=method, width=w, height=h,
                                                    views=v), "series": label, "repeat": seed})
            continue
        folder, seconds = bench_scene(out / "scenes", "cards", w, h, v, aa_samples=args.aa_samples,
                                      lens_samples=args.lens_samples)
        generation[folder.name] = seconds
        print(f"[{i + 1}/{len(cells)}] {folder.name} ({series} series; generated in {seconds:.0f} s)", flush=True)
        for seed in range(args.repeats):  # the repeats interleave: a slow spell of the machine spreads over cells
            for backbone, method, label in cell_pairs(series, size_pairs, view_pairs):
                metrics = run_cell(out, folder, backbone, method, args.profile, steps_of.get(backbone), args.threads,
                                   args.overrides, args.curve_points, seed=seed)
                rows.append({**row_from_metrics(metrics, backbone=backbone, method=method, width=w, height=h, views=v),
                             "series": label, "repeat": seed})
    cells_rows = median_rows(rows)
    size_rows = [r for r in cells_rows if r["series"] in ("size", "both")]
    view_rows = [r for r in cells_rows if r["series"] in ("views", "both")]
    fits = {"pixels": exponents(size_rows, "pixels"), "views": exponents(view_rows, "views")}
    variation = {"sizes": size_variation(size_rows), "repeats": repeat_spread(rows) if args.repeats > 1 else {}}
    plot_note = write_plot(out / "scaling.png", size_rows)
    result = dict(
        command=" ".join(["python -m benchmarks.scaling", *(argv if argv is not None else sys.argv[1:])]),
        date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), profile=args.profile,
        steps={b: list(s) for b, s in steps_of.items()} or "profile", threads=args.threads,
        scene_samples=dict(aa_samples=args.aa_samples, lens_samples=args.lens_samples),
        repeats=args.repeats, scene_generation_seconds=generation, plateau_db=PLATEAU_DB, rows=rows,
        cells=cells_rows, exponents=fits, step_variation=variation,
        plot=None if plot_note else "scaling.png", plot_note=plot_note, not_run=missing,
        wall_seconds=time.perf_counter() - started,
    )
    atomic_write_json(out / "scaling.json", result)
    md = ["# Scaling with image size and view count", "",
          f"`{result['command']}`, {result['date']}, device {rows[0]['device'] if rows else '?'}, "
          f"{args.threads} thread(s) per run, profile={args.profile}, steps {result['steps']}, scenes rendered with "
          f"{args.aa_samples} / {args.lens_samples} rays per sharp / blurred pixel; wall {result['wall_seconds']:.0f} s.",
          "", *table_markdown(rows, "repeat" if args.repeats > 1 else None), "",
          *(["Median over the repeats:", "", *table_markdown(cells_rows, "repeats"), ""] if args.repeats > 1 else []),
          *variation_markdown("Variation of the per-step costs across sizes (max / min - 1 of the "
                              + ("medians" if args.repeats > 1 else "runs") + "):", variation["sizes"]), "",
          *(variation_markdown("Spread of the repeats of one cell ((max - min) / median):", variation["repeats"]) + [""]
            if args.repeats > 1 else []),
          *exponent_markdown(fits["pixels"], "pixels"), "",
          *exponent_markdown(fits["views"], "views"), "",
          "Plot: scaling.png" if plot_note is None else f"Plot: not written ({plot_note}).",
          *([f"Not run (no finished run): {', '.join(missing)}."] if missing else [])]
    atomic_write_text(out / "scaling.md", "\n".join(md) + "\n")
    print("\n".join(md[4:]))
    print(f"wrote {out / 'scaling.json'}, {out / 'scaling.md'}" + ("" if plot_note else f", {out / 'scaling.png'}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
