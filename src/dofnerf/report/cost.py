"""Cost and lens-recovery tables.

Cost, in the manner of the supplement's section 7 (RTX 3090, scene camera, 400k iterations: NeRF
6h26min, DoF-NeRF 6h41min, +3.8%; rendering 3.36 vs 3.38 s per 497x331 image, +0.6%; about 6 GB each):
for every scene that has both a baseline run and a DoF-NeRF run (row ``both``) of the same backbone,
the training milliseconds per step averaged over the whole run (``train_seconds / steps``, what the
supplement's totals measure), the DoF overhead in percent, the per-phase step medians, the seconds per
rendered all-in-focus image, peak memory and the device.

Lens recovery (beyond the paper): for runs whose scene has ground-truth lenses (built-in scenes),
the learned aperture K and focus disparity against the truth, per scene and per training image.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Optional, Sequence

from dofnerf.io import atomic_write_text
from dofnerf.report.collect import ROW_BASELINE, TableRuns
from dofnerf.runs.record import MetricsRecord

PAPER_COST = {
    "device": "NVIDIA RTX 3090 (paper, scene camera)",
    "nerf_ms_per_step": (6 * 3600 + 26 * 60) * 1000.0 / 400_000,
    "dof_ms_per_step": (6 * 3600 + 41 * 60) * 1000.0 / 400_000,
    "nerf_s_per_image": 3.36,
    "dof_s_per_image": 3.38,
    "memory_mb": 6 * 1024.0,
}
"""The supplement's section 7 figures, as ms per step and s per image."""


def _num(value: Any) -> Optional[float]:
    try:
        return None if value is None or isinstance(value, bool) else float(value)
    except (TypeError, ValueError):
        return None


def ms_per_step(metrics: MetricsRecord) -> Optional[float]:
    """Whole-run training milliseconds per step (train_seconds / steps)."""
    seconds, steps = _num(metrics.train_seconds), _num(metrics.steps)
    return seconds * 1000.0 / steps if seconds is not None and steps else None


def rays_per_step(metrics: MetricsRecord, *, joint: bool) -> Optional[int]:
    """Rays of one training step from the run's config: ``train.batch_rays``, or for a DoF-NeRF run's
    joint steps the patch's ``train.patch_size ** 2``; None when the record has no config."""
    train = (metrics.config or {}).get("train") or {}
    method = (metrics.config or {}).get("method") or {}
    if joint and method.get("dof"):
        size = _num(train.get("patch_size"))
        return int(size) ** 2 if size else None
    rays = _num(train.get("batch_rays"))
    return int(rays) if rays else None


def equal_rays(nerf: Optional[int], dof_pretrain: Optional[int], dof_joint: Optional[int]) -> Optional[str]:
    """``yes`` when NeRF's steps and both phases of DoF-NeRF's train on as many rays (the overhead is
    then like with like), ``no`` when they differ, None when a count is unknown."""
    if nerf is None or dof_pretrain is None or dof_joint is None:
        return None
    return "yes" if nerf == dof_pretrain == dof_joint else "no"


def overhead_percent(dof: Optional[float], base: Optional[float]) -> Optional[float]:
    """(dof / base - 1) * 100, None when either is unknown or base is not positive."""
    return (dof / base - 1.0) * 100.0 if dof is not None and base is not None and base > 0 else None


def cost_rows(tables: Sequence[TableRuns]) -> list[dict[str, Any]]:
    """One row per (table, scene, backbone) holding both a baseline and a DoF-NeRF (both) run."""
    rows = []
    for runs in tables:
        for key, base in sorted(runs.runs.items()):
            if key.row != ROW_BASELINE:
                continue
            dof = next((r for k, r in runs.runs.items() if k.scene == key.scene and k.backbone == key.backbone
                        and k.row == "both" and k.variant == key.variant), None)
            if dof is None or base.metrics is None or dof.metrics is None:
                continue
            b, d = base.metrics, dof.metrics
            timing = d.timing_ms or {}
            row = {
                "table": runs.table, "scene": key.scene, "backbone": key.backbone,
                "device": b.device if b.device == d.device else f"{b.device} / {d.device}",
                "nerf_ms_per_step": ms_per_step(b), "dof_ms_per_step": ms_per_step(d),
                "dof_pretrain_step_ms": _num(timing.get("pretrain_step_ms")),
                "dof_joint_step_ms": _num(timing.get("joint_step_ms")),
                "scatter_overhead_ratio": _num(timing.get("scatter_overhead_ratio")),
                "nerf_s_per_image": _num(b.render_seconds_per_image),
                "dof_s_per_image": _num(d.render_seconds_per_image),
                "nerf_peak_mb": _num(b.peak_memory_mb), "dof_peak_mb": _num(d.peak_memory_mb),
                "nerf_steps": b.steps, "dof_steps": d.steps,
            }
            row["nerf_rays_per_step"] = rays_per_step(b, joint=False)
            row["dof_joint_rays_per_step"] = rays_per_step(d, joint=True)
            row["equal_rays"] = equal_rays(row["nerf_rays_per_step"], rays_per_step(d, joint=False),
                                           row["dof_joint_rays_per_step"])
            row["lens_search_s"] = _num(d.lens_search_seconds)
            search_ms = (row["lens_search_s"] or 0.0) * 1000.0 / d.steps if d.steps else None
            row["dof_ms_per_step_without_search"] = (row["dof_ms_per_step"] - search_ms
                                                     if row["dof_ms_per_step"] is not None and search_ms is not None
                                                     else None)
            row["train_overhead_pct"] = overhead_percent(row["dof_ms_per_step"], row["nerf_ms_per_step"])
            row["train_overhead_without_search_pct"] = overhead_percent(row["dof_ms_per_step_without_search"],
                                                                        row["nerf_ms_per_step"])
            row["render_overhead_pct"] = overhead_percent(row["dof_s_per_image"], row["nerf_s_per_image"])
            rows.append(row)
    return rows


def _f(value: Optional[float], spec: str, missing: str = "n/a") -> str:
    return missing if value is None else format(value, spec)


COST_COLUMNS = [
    ("Table", "table", "d"), ("Scene", "scene", "s"), ("Backbone", "backbone", "s"),
    ("NeRF ms/step", "nerf_ms_per_step", ".2f"), ("DoF-NeRF ms/step", "dof_ms_per_step", ".2f"),
    ("train overhead %", "train_overhead_pct", "+.1f"), ("lens search s", "lens_search_s", ".2f"),
    ("overhead without lens search %", "train_overhead_without_search_pct", "+.1f"),
    ("NeRF rays/step", "nerf_rays_per_step", "d"), ("DoF joint rays/step", "dof_joint_rays_per_step", "d"),
    ("equal rays/step", "equal_rays", "s"),
    ("DoF pretrain ms/step", "dof_pretrain_step_ms", ".2f"),
    ("DoF joint ms/step", "dof_joint_step_ms", ".2f"), ("scatter probe ratio", "scatter_overhead_ratio", ".3f"),
    ("NeRF s/image", "nerf_s_per_image", ".3f"), ("DoF-NeRF s/image", "dof_s_per_image", ".3f"),
    ("render overhead %", "render_overhead_pct", "+.1f"), ("NeRF peak MB", "nerf_peak_mb", ".0f"),
    ("DoF-NeRF peak MB", "dof_peak_mb", ".0f"), ("Device", "device", "s"),
]


def render_cost_markdown(rows: Sequence[dict]) -> str:
    p = PAPER_COST
    lines = [
        "## Cost of training and rendering (supplement section 7)", "",
        "ms/step = training seconds / steps over the whole run (both phases for DoF-NeRF, the lens search "
        "at the switch included; the scatter cost probe's timings are measurement and left out); lens "
        "search s is that search alone; the overhead compares like with like only where NeRF's rays per "
        "step equal those of both DoF-NeRF phases (the joint step's: patch size squared), column "
        "\"equal rays/step\" (`profile=bench` has 576 in every step); s/image = one all-in-focus test "
        "view. Peak memory is GPU memory on CUDA, process RSS on CPU. The two methods' cells are separate "
        "runs, so on a shared machine their ratio carries the machine's drift between them (several per "
        "cent on 2 CPU cores); `python -m benchmarks.method_cost` measures the ratio within one run "
        "(both methods' steps interleaved in one process).", "",
        f"Paper ({p['device']}, 400k steps): NeRF {p['nerf_ms_per_step']:.1f} ms/step, DoF-NeRF "
        f"{p['dof_ms_per_step']:.1f} ms/step ({overhead_percent(p['dof_ms_per_step'], p['nerf_ms_per_step']):+.1f}%); "
        f"rendering {p['nerf_s_per_image']:.2f} vs {p['dof_s_per_image']:.2f} s/image "
        f"({overhead_percent(p['dof_s_per_image'], p['nerf_s_per_image']):+.1f}%); about 6 GB each.", "",
    ]
    if not rows:
        return "\n".join(lines + ["No scene has both a baseline and a DoF-NeRF run yet.", ""])
    lines.append("| " + " | ".join(c[0] for c in COST_COLUMNS) + " |")
    lines.append("|" + "|".join("---" if spec == "s" else "---:" for _, _, spec in COST_COLUMNS) + "|")
    for row in rows:
        cells = [("n/a" if row[k] is None else str(row[k])) if spec in ("s", "d") else _f(row[k], spec)
                 for _, k, spec in COST_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def render_cost_csv(rows: Sequence[dict]) -> str:
    buffer = io.StringIO()
    keys = [k for _, k, _ in COST_COLUMNS] + ["nerf_steps", "dof_steps"]
    writer = csv.DictWriter(buffer, fieldnames=keys, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("n/a" if row.get(k) is None else row.get(k)) for k in keys})
    return buffer.getvalue()


# --------------------------------------------------------------------------------------------------
# lens recovery


def lens_rows(tables: Sequence[TableRuns]) -> tuple[list[dict], list[dict]]:
    """(summary per run, per-image rows) for DoF runs whose lens report has ground truth."""
    summary, images = [], []
    for runs in tables:
        for key, run in sorted(runs.runs.items()):
            lens = (run.metrics.lens if run.metrics is not None else None) or {}
            per_image = [r for r in lens.get("per_image") or [] if r.get("K_true") is not None
                         or r.get("focus_disparity_true") is not None]
            if not per_image:
                continue
            focus_err = [abs(r["focus_disparity"] - r["focus_disparity_true"]) for r in per_image
                         if r.get("focus_disparity") is not None and r.get("focus_disparity_true") is not None]
            k_err = [r["K_rel_error"] for r in per_image if r.get("K_rel_error") is not None]
            s = lens.get("summary") or {}
            summary.append({
                "table": runs.table, "scene": key.scene, "row": key.row, "backbone": key.backbone,
                "images": len(per_image),
                "K_mean_rel_error": s.get("K_mean_rel_error", sum(k_err) / len(k_err) if k_err else None),
                "focus_mean_abs_error": sum(focus_err) / len(focus_err) if focus_err else None,
                "focus_order_ok": s.get("focus_order_ok"),
            })
            for r in per_image:
                images.append({"table": runs.table, "scene": key.scene, "row": key.row, "backbone": key.backbone,
                               **{k: r.get(k) for k in ("index", "kind", "K", "K_true", "K_rel_error",
                                                        "focus_disparity", "focus_disparity_true")}})
    return summary, images


def render_lens_markdown(summary: Sequence[dict], images: Sequence[dict]) -> str:
    lines = ["## Lens recovery (learned vs true, scenes with ground truth)", ""]
    if not summary:
        return "\n".join(lines + ["No DoF run on a scene with ground-truth lenses.", ""])
    lines += ["K in pixels per unit disparity; focus as disparity (1 / depth), dataset units.", "",
              "| Table | Scene | Row | Backbone | images | K mean rel. error | focus mean abs. error | focus order ok |",
              "|---|---|---|---|---:|---:|---:|---|"]
    for s in summary:
        order = {True: "yes", False: "no"}.get(s["focus_order_ok"], "n/a")
        lines.append(f"| {s['table']} | {s['scene']} | {s['row']} | {s['backbone']} | {s['images']} | "
                     f"{_f(s['K_mean_rel_error'], '.3f')} | {_f(s['focus_mean_abs_error'], '.4f')} | {order} |")
    lines += ["", "### Per training image", "",
              "| Table | Scene | Row | image | kind | K | K true | focus disp. | focus disp. true |",
              "|---|---|---|---:|---|---:|---:|---:|---:|"]
    for r in images:
        lines.append(f"| {r['table']} | {r['scene']} | {r['row']} | {r['index']} | {r['kind']} | {_f(r['K'], '.3f')} | "
                     f"{_f(r['K_true'], '.3f')} | {_f(r['focus_disparity'], '.4f')} | {_f(r['focus_disparity_true'], '.4f')} |")
    return "\n".join(lines) + "\n"


def render_lens_csv(images: Sequence[dict]) -> str:
    buffer = io.StringIO()
    keys = ["table", "scene", "row", "backbone", "index", "kind", "K", "K_true", "K_rel_error", "focus_disparity",
            "focus_disparity_true"]
    writer = csv.DictWriter(buffer, fieldnames=keys, lineterminator="\n")
    writer.writeheader()
    for r in images:
        writer.writerow({k: ("n/a" if r.get(k) is None else r.get(k)) for k in keys})
    return buffer.getvalue()


def write_cost_and_lens(tables: Sequence[TableRuns], out_dir: str | Path) -> list[Path]:
    out_dir = Path(out_dir)
    rows = cost_rows(tables)
    summary, images = lens_rows(tables)
    return [
        atomic_write_text(out_dir / "cost.md", render_cost_markdown(rows)),
        atomic_write_text(out_dir / "cost.csv", render_cost_csv(rows)),
        atomic_write_text(out_dir / "lens.md", render_lens_markdown(summary, images)),
        atomic_write_text(out_dir / "lens.csv", render_lens_csv(images)),
    ]
