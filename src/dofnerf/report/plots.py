"""Speed against error: all-in-focus PSNR versus wall-clock time from each run's ``curve``.

Each run logs ``curve = [{step, wall_seconds, psnr}, ...]`` (PSNR on a fixed subset of test views at
fixed step intervals). One PNG per table (a line per cell) and one per backbone (every run of that
backbone across tables, coloured by model row). matplotlib with the Agg backend (no display).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

from dofnerf.io import atomic_write
from dofnerf.report.collect import Run, TableRuns

ROW_COLOURS = {"baseline": "tab:blue", "both": "tab:red", "aperture_only": "tab:orange", "focus_only": "tab:green",
               "neither": "tab:gray"}
LINESTYLES = ("-", "--", ":", "-.")


def curve_points(run: Run) -> tuple[list[float], list[float]]:
    """(wall seconds, PSNR) of a run's curve, points with a missing or non-finite value dropped."""
    xs, ys = [], []
    for point in (run.metrics.curve if run.metrics is not None else None) or []:
        t, p = point.get("wall_seconds"), point.get("psnr")
        if isinstance(t, (int, float)) and isinstance(p, (int, float)) and p == p and t == t:
            xs.append(float(t))
            ys.append(float(p))
    return xs, ys


def _plot(lines: Sequence[tuple[str, str, str, list[float], list[float]]], title: str, path: Path) -> Optional[Path]:
    """lines: (label, colour, linestyle, xs, ys). Returns the path, or None when nothing to draw."""
    lines = [l for l in lines if l[3]]
    if not lines:
        return None
    import matplotlib  # imported when a plot is drawn: about a second of start-up

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.5), dpi=100)
    for label, colour, style, xs, ys in lines:
        ax.plot(xs, ys, linestyle=style, color=colour, marker="o", markersize=2.5, linewidth=1.2, label=label)
    ax.set_xlabel("wall-clock time (s)")
    ax.set_ylabel("all-in-focus PSNR (dB)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="lower right", ncol=2 if len(lines) > 8 else 1)
    fig.tight_layout()
    try:
        atomic_write(path, lambda p: fig.savefig(p, format="png"))
    finally:
        plt.close(fig)
    return path


def plot_table(runs: TableRuns, out_dir: str | Path) -> Optional[Path]:
    """plots/tab<N>_psnr_vs_time.png: one line per finished cell."""
    scenes = sorted({k.scene for k in runs.runs})
    lines = []
    for key, run in sorted(runs.runs.items()):
        xs, ys = curve_points(run)
        style = LINESTYLES[scenes.index(key.scene) % len(LINESTYLES)]
        lines.append((f"{key.scene} / {key.row} / {key.backbone}", ROW_COLOURS.get(key.row, "black"), style, xs, ys))
    return _plot(lines, f"Table {runs.table} ({runs.suite or '?'}): PSNR vs time", Path(out_dir) / f"tab{runs.table}_psnr_vs_time.png")


def plot_backbones(tables: Sequence[TableRuns], out_dir: str | Path) -> list[Path]:
    """plots/backbone_<name>_psnr_vs_time.png: every run of that backbone."""
    by_backbone: dict[str, list] = {}
    for runs in tables:
        for key, run in sorted(runs.runs.items()):
            xs, ys = curve_points(run)
            by_backbone.setdefault(key.backbone, []).append((runs.table, key, xs, ys))
    written = []
    for backbone, entries in sorted(by_backbone.items()):
        labels = sorted({(t, k.scene) for t, k, _, _ in entries})
        lines = [(f"tab{t} {k.scene} / {k.row}", ROW_COLOURS.get(k.row, "black"),
                  LINESTYLES[labels.index((t, k.scene)) % len(LINESTYLES)], xs, ys) for t, k, xs, ys in entries]
        path = _plot(lines, f"backbone {backbone}: PSNR vs time", Path(out_dir) / f"backbone_{backbone}_psnr_vs_time.png")
        if path is not None:
            written.append(path)
    return written
