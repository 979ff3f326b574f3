"""The generalisation suite's summary: DoF-NeRF against NeRF over a set of procedural scenes.

Reads every finished cell (metrics.json) under a suite sweep folder (``dofnerf-train +sweep=suite/<seeds>``)
and, per scene and backbone, pairs the NeRF and the DoF-NeRF run. Per scene: the scene kind and its true
largest CoC radius, both PSNRs and the gain, the training times, lens recovery (median K error, worst
focus error as a fraction of the image's disparity range) and the in-focus decisions (shallow images
taken as sharp, sharp images given a blur; :mod:`dofnerf.dof.recovery`). Per backbone: mean gain over
the shallow scenes, worst gain, |gain| on all-in-focus scenes; and the time the grid backbone takes to
reach the NeRF backbone's final PSNR, as a fraction of NeRF's training time (from the PSNR-vs-time
curves of the same sweep), for NeRF and for DoF-NeRF. Each target is printed with PASS / FAIL.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence

from dofnerf.errors import DofnerfError

METRICS_FILE = "metrics.json"

#: The suite's targets (evaluation seeds, profile=cpu).
TARGET_MEAN_GAIN_DB = {"nerf": 1.0, "grid": 1.5}
TARGET_WORST_GAIN_DB = -0.1
TARGET_ALL_IN_FOCUS_ABS_GAIN_DB = 0.1
TARGET_K_MEDIAN_REL_ERROR = 0.15
TARGET_FOCUS_ERROR_FRACTION = 0.10
TARGET_TIME_FRACTION = 0.2


@dataclass
class SceneRow:
    """One scene and backbone: the NeRF and DoF-NeRF runs' figures."""

    scene: str
    backbone: str
    kind: str
    max_coc_px: Optional[float]
    nerf_psnr: Optional[float] = None
    dof_psnr: Optional[float] = None
    nerf_seconds: Optional[float] = None
    dof_seconds: Optional[float] = None
    nerf_curve: list = field(default_factory=list)
    dof_curve: list = field(default_factory=list)
    lens: dict = field(default_factory=dict)

    @property
    def gain(self) -> Optional[float]:
        return None if self.nerf_psnr is None or self.dof_psnr is None else self.dof_psnr - self.nerf_psnr


def _scene_facts(scene: str) -> tuple[str, Optional[float]]:
    from dofnerf.data.scenes.procedural import procedural_seed, procedural_spec, scene_kind

    seed = procedural_seed(scene)
    if seed is None:
        return "named", None
    spec = procedural_spec(seed)
    return scene_kind(seed), float(spec.extras["max_coc_px_at_128"])


def collect_suite(sweep_dir: str | Path) -> list[SceneRow]:
    """Pair the finished NeRF and DoF-NeRF cells of every (scene, backbone) under ``sweep_dir``."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise DofnerfError(f"sweep_dir={sweep_dir}: folder not found")
    rows: dict[tuple[str, str], SceneRow] = {}
    for path in sorted(sweep_dir.rglob(METRICS_FILE)):
        if any(part.startswith(".") for part in path.relative_to(sweep_dir).parts):
            continue
        try:
            metrics = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if metrics.get("status") != "finished":
            continue
        identity = metrics.get("identity") or {}
        scene, backbone, method = identity.get("scene"), identity.get("backbone"), identity.get("method")
        if scene is None or backbone is None or method not in ("nerf", "dof"):
            continue
        key = (str(scene), str(backbone))
        if key not in rows:
            kind, coc = _scene_facts(str(scene))
            rows[key] = SceneRow(scene=str(scene), backbone=str(backbone), kind=kind, max_coc_px=coc)
        row = rows[key]
        psnr = (metrics.get("metrics") or {}).get("psnr")
        setattr(row, f"{method}_psnr", psnr)
        setattr(row, f"{method}_seconds", metrics.get("train_seconds"))
        setattr(row, f"{method}_curve", list(metrics.get("curve") or []))
        if method == "dof":
            row.lens = ((metrics.get("lens") or {}).get("summary")) or {}
            if row.lens.get("true_max_radius_px_max") is not None:
                # the largest CoC the training images really have (from their depth maps), at this size
                row.max_coc_px = float(row.lens["true_max_radius_px_max"])
    return sorted(rows.values(), key=lambda r: (r.backbone, _seed_order(r.scene)))


def _seed_order(scene: str) -> tuple[int, str]:
    from dofnerf.data.scenes.procedural import procedural_seed

    seed = procedural_seed(scene)
    return (seed if seed is not None else -1, scene)


def time_to_reach(curve: Sequence[dict], target_psnr: float) -> Optional[float]:
    """First training wall time (s) at which ``curve`` reaches ``target_psnr`` (None: never)."""
    for point in curve:
        if point.get("psnr") is not None and point["psnr"] >= target_psnr:
            return float(point["wall_seconds"])
    return None


def grid_time_fractions(rows: Sequence[SceneRow]) -> list[dict[str, Any]]:
    """Per scene: time the grid backbone takes to reach the NeRF backbone's final PSNR, as a fraction
    of the NeRF backbone's training time, for method NeRF and for DoF-NeRF."""
    by_scene: dict[str, dict[str, SceneRow]] = {}
    for row in rows:
        by_scene.setdefault(row.scene, {})[row.backbone] = row
    out = []
    for scene, pair in by_scene.items():
        if "nerf" not in pair or "grid" not in pair:
            continue
        entry: dict[str, Any] = {"scene": scene}
        for method in ("nerf", "dof"):
            target = getattr(pair["nerf"], f"{method}_psnr")
            seconds = getattr(pair["nerf"], f"{method}_seconds")
            reached = time_to_reach(getattr(pair["grid"], f"{method}_curve"), target) if target is not None else None
            entry[f"{method}_seconds_to_reach"] = reached
            entry[f"{method}_fraction"] = reached / seconds if reached is not None and seconds else None
        out.append(entry)
    return out


def _median(values: Sequence[float]) -> Optional[float]:
    ordered = sorted(values)
    if not ordered:
        return None
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])


def summarise_suite(rows: Sequence[SceneRow]) -> dict[str, Any]:
    """Per backbone means, worst cases, lens figures and the target checks."""
    summary: dict[str, Any] = {"backbones": {}, "checks": []}
    for backbone in sorted({r.backbone for r in rows}):
        mine = [r for r in rows if r.backbone == backbone and r.gain is not None]
        shallow = [r for r in mine if r.kind != "all_in_focus"]
        sharp = [r for r in mine if r.kind == "all_in_focus"]
        lens = [r.lens for r in mine if r.lens]
        # the median over every shallow image of the shallow scenes (the scenes' own lists)
        K_errors = [e for r in shallow if r.lens for e in (r.lens.get("K_rel_errors") or [])]
        focus = [l["focus_error_fraction_max"] for l in lens if l.get("focus_error_fraction_max") is not None]
        entry = {
            "scenes": len(mine),
            "shallow_scenes": len(shallow),
            "mean_gain_shallow": sum(r.gain for r in shallow) / len(shallow) if shallow else None,
            "worst_gain_shallow": min((r.gain for r in shallow), default=None),
            "max_abs_gain_all_in_focus": max((abs(r.gain) for r in sharp), default=None),
            "K_median_rel_error": _median(K_errors),
            "focus_error_fraction_max": max(focus) if focus else None,
            "shallow_taken_in_focus": sum(int(l.get("shallow_taken_in_focus") or 0) for l in lens),
            "in_focus_given_blur": sum(int(l.get("in_focus_given_blur") or 0) for l in lens),
            "nerf_seconds": sum(r.nerf_seconds or 0.0 for r in mine),
            "dof_seconds": sum(r.dof_seconds or 0.0 for r in mine),
        }
        summary["backbones"][backbone] = entry
        target = TARGET_MEAN_GAIN_DB.get(backbone)
        if target is not None and entry["mean_gain_shallow"] is not None:
            summary["checks"].append((f"{backbone}: mean gain over shallow scenes >= +{target:.1f} dB",
                                      entry["mean_gain_shallow"] >= target, f"{entry['mean_gain_shallow']:+.3f} dB"))
        if entry["worst_gain_shallow"] is not None:
            summary["checks"].append((f"{backbone}: no shallow scene below {TARGET_WORST_GAIN_DB:+.1f} dB",
                                      entry["worst_gain_shallow"] >= TARGET_WORST_GAIN_DB,
                                      f"worst {entry['worst_gain_shallow']:+.3f} dB"))
        if entry["max_abs_gain_all_in_focus"] is not None:
            summary["checks"].append((f"{backbone}: |gain| <= {TARGET_ALL_IN_FOCUS_ABS_GAIN_DB} dB on all-in-focus scenes",
                                      entry["max_abs_gain_all_in_focus"] <= TARGET_ALL_IN_FOCUS_ABS_GAIN_DB,
                                      f"largest {entry['max_abs_gain_all_in_focus']:.3f} dB"))
        if lens:
            summary["checks"].append((f"{backbone}: no shallow image taken as in focus, no sharp image blurred",
                                      entry["shallow_taken_in_focus"] == 0 and entry["in_focus_given_blur"] == 0,
                                      f"{entry['shallow_taken_in_focus']} / {entry['in_focus_given_blur']}"))
        if entry["K_median_rel_error"] is not None:
            summary["checks"].append((f"{backbone}: median |K - K_true| / K_true <= {TARGET_K_MEDIAN_REL_ERROR:.0%}",
                                      entry["K_median_rel_error"] <= TARGET_K_MEDIAN_REL_ERROR,
                                      f"{entry['K_median_rel_error']:.1%} (median over {len(K_errors)} shallow images)"))
        if entry["focus_error_fraction_max"] is not None:
            summary["checks"].append((f"{backbone}: focus within {TARGET_FOCUS_ERROR_FRACTION:.0%} of the disparity range on every image",
                                      entry["focus_error_fraction_max"] <= TARGET_FOCUS_ERROR_FRACTION,
                                      f"worst {entry['focus_error_fraction_max']:.1%}"))
    fractions = grid_time_fractions(rows)
    summary["grid_time_fractions"] = fractions
    for method, label in (("nerf", "grid reaches NeRF's final PSNR"), ("dof", "grid + DoF reaches NeRF + DoF's final PSNR")):
        values = [f[f"{method}_fraction"] for f in fractions]
        known = [v for v in values if v is not None]
        if not values:
            continue
        # a scene where the grid never reaches NeRF's PSNR counts as a fraction above any target
        median = _median([v if v is not None else float("inf") for v in values])
        summary[f"grid_{method}_median_fraction"] = median
        summary["checks"].append((f"{label} in <= 1/5 of its time (median scene)",
                                  median is not None and median <= TARGET_TIME_FRACTION,
                                  f"median {median:.3f} ({len(known)} of {len(values)} scenes reached)"))
    return summary


def _f(value: Optional[float], spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def render_suite_markdown(rows: Sequence[SceneRow], summary: dict[str, Any], title: str) -> str:
    lines = [f"# {title}", "", "| scene | kind | max CoC px | backbone | NeRF dB | DoF-NeRF dB | gain dB | NeRF s | DoF s | "
             "K err (median) | focus err (worst) | shallow as sharp | sharp blurred |",
             "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r.scene} | {r.kind} | {_f(r.max_coc_px, '.2f')} | {r.backbone} | {_f(r.nerf_psnr, '.3f')} | "
            f"{_f(r.dof_psnr, '.3f')} | {_f(r.gain, '+.3f')} | {_f(r.nerf_seconds, '.0f')} | {_f(r.dof_seconds, '.0f')} | "
            f"{_f(r.lens.get('K_median_rel_error'), '.1%')} | {_f(r.lens.get('focus_error_fraction_max'), '.1%')} | "
            f"{r.lens.get('shallow_taken_in_focus', 'n/a')} | {r.lens.get('in_focus_given_blur', 'n/a')} |")
    lines += ["", "| backbone | scenes | mean gain (shallow) | worst gain (shallow) | max abs gain (all in focus) | "
              "K err | focus err | NeRF s | DoF s |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for backbone, e in summary["backbones"].items():
        lines.append(f"| {backbone} | {e['scenes']} | {_f(e['mean_gain_shallow'], '+.3f')} | {_f(e['worst_gain_shallow'], '+.3f')} | "
                     f"{_f(e['max_abs_gain_all_in_focus'], '.3f')} | {_f(e['K_median_rel_error'], '.1%')} | "
                     f"{_f(e['focus_error_fraction_max'], '.1%')} | {e['nerf_seconds']:.0f} | {e['dof_seconds']:.0f} |")
    if summary.get("grid_time_fractions"):
        lines += ["", "| scene | grid to NeRF's final (fraction of NeRF's time) | grid + DoF to NeRF + DoF's final |",
                  "|---|---:|---:|"]
        for f in summary["grid_time_fractions"]:
            lines.append(f"| {f['scene']} | {_f(f['nerf_fraction'], '.3f')} | {_f(f['dof_fraction'], '.3f')} |")
    lines += ["", "Targets:", ""]
    for text, ok, value in summary["checks"]:
        lines.append(f"- {'PASS' if ok else 'FAIL'} {text}: {value}")
    return "\n".join(lines) + "\n"


SUITE_CSV_COLUMNS = ["scene", "kind", "max_coc_px", "backbone", "nerf_psnr", "dof_psnr", "gain", "nerf_seconds",
                     "dof_seconds", "K_median_rel_error", "focus_error_fraction_max", "shallow_taken_in_focus",
                     "in_focus_given_blur"]


def render_suite_csv(rows: Sequence[SceneRow]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=SUITE_CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({
            "scene": r.scene, "kind": r.kind, "max_coc_px": r.max_coc_px, "backbone": r.backbone,
            "nerf_psnr": r.nerf_psnr, "dof_psnr": r.dof_psnr, "gain": r.gain, "nerf_seconds": r.nerf_seconds,
            "dof_seconds": r.dof_seconds, "K_median_rel_error": r.lens.get("K_median_rel_error"),
            "focus_error_fraction_max": r.lens.get("focus_error_fraction_max"),
            "shallow_taken_in_focus": r.lens.get("shallow_taken_in_focus"),
            "in_focus_given_blur": r.lens.get("in_focus_given_blur"),
        })
    return buffer.getvalue()


def write_suite_report(sweep_dir: str | Path, out_dir: Optional[str | Path] = None, title: Optional[str] = None) -> tuple[str, list[Path]]:
    """Collect ``sweep_dir``, write suite.md / suite.csv / suite.json into ``out_dir`` (default
    ``<sweep_dir>/report``); returns (the Markdown, the paths)."""
    from dofnerf.io import atomic_write_json, atomic_write_text

    sweep_dir = Path(sweep_dir)
    rows = collect_suite(sweep_dir)
    if not rows:
        raise DofnerfError(f"sweep_dir={sweep_dir}: no finished cells found")
    summary = summarise_suite(rows)
    out = Path(out_dir) if out_dir is not None else sweep_dir / "report"
    text = render_suite_markdown(rows, summary, title or f"Generalisation suite: {sweep_dir}")
    record = {"rows": [{**{k: getattr(r, k) for k in ("scene", "backbone", "kind", "max_coc_px", "nerf_psnr", "dof_psnr",
                                                      "nerf_seconds", "dof_seconds")}, "gain": r.gain, "lens": r.lens}
                       for r in rows],
              "summary": {**summary, "checks": [{"target": t, "pass": ok, "value": v} for t, ok, v in summary["checks"]]}}
    paths = [atomic_write_text(out / "suite.md", text), atomic_write_text(out / "suite.csv", render_suite_csv(rows)),
             atomic_write_json(out / "suite.json", record)]
    return text, paths
