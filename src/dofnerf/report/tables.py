"""Per-table Markdown, LaTeX and CSV in the supplement's layout, with the paper's numbers beside ours.

Layout (supplement Tables 2-6): one block of rows per scene, one row per model (the baseline, then
"ours"; Table 6 adds the Aperture / Focus columns), PSNR / SSIM / LPIPS, the best value per scene and
metric in bold (highest PSNR and SSIM, lowest LPIPS; only when at least two values are present). Then
the paper's numbers for the same scene and model, and for the paper suite the difference ours - paper.
Built-in benchmark tables show the numbers of the paper scene each built-in scene stands in for
(``report.paper_scenes`` of the sweep config) without a difference: the scenes are not the same.

LPIPS that could not be computed (``metrics.lpips`` null, e.g. no cached ImageNet weights) prints as
``n/a``, never 0; a missing cell prints as ``--`` and is listed under "Missing or failed cells" with the
command that reruns it.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Optional, Sequence

from dofnerf.errors import DofnerfError
from dofnerf.io import atomic_write_text
from dofnerf.report.collect import ROW_BASELINE, CellKey, TableRuns, summarise_keys
from dofnerf.report.findings import render_findings

METRICS = ("psnr", "ssim", "lpips")
HIGHER_IS_BETTER = {"psnr": True, "ssim": True, "lpips": False}
DECIMALS = {"psnr": 3, "ssim": 4, "lpips": 4}
METRIC_LABELS = {"psnr": "PSNR", "ssim": "SSIM", "lpips": "LPIPS"}
NOT_AVAILABLE = "n/a"
MISSING = "--"

TITLES = {
    2: "Comparison of NeRF and DoF-NeRF on the real-world dataset",
    3: "Comparison of NeRF and DoF-NeRF on the synthetic dataset",
    4: "Comparison of DS-NeRF and DoF-NeRF (DS-NeRF backbone) on the synthetic dataset",
    5: "Comparison of NeRF and DoF-NeRF on the all-in-focus dataset",
    6: "Ablation of the learnable lens parameters",
}
ROW_ORDER = {2: ("baseline", "released", "both"), 3: ("baseline", "released", "both"),
             4: ("baseline", "released", "both"), 5: ("baseline", "released", "both"),
             6: ("baseline", "aperture_only", "focus_only", "both", "released_aperture_only", "released_focus_only",
                 "released")}
ROW_FLAGS = {"both": (True, True), "aperture_only": (True, False), "focus_only": (False, True), "neither": (False, False)}
ROW_FLAGS.update({f"released_{k}": v for k, v in list(ROW_FLAGS.items())})
ROW_FLAGS["released"] = (True, True)
ROW_LABELS = {"released": "released", "released_aperture_only": "released", "released_focus_only": "released"}
"""Model column of DoF rows: ``ours`` (dofnerf's method) or ``released`` (method dof_paper)."""
BACKBONE_LABELS = {"nerf": "NeRF", "dsnerf": "DSNeRF", "grid": "Grid", "dsgrid": "DS-Grid"}
#: The paper's backbone whose numbers are shown beside a stand-in backbone's cells (for orientation:
#: the built-in tables run the grid, and the depth loss on the grid, where the paper ran NeRF / DS-NeRF).
REFERENCE_BACKBONE = {"grid": "nerf", "dsgrid": "dsnerf"}
REFERENCE_CSV = "paper_tables.csv"


# --------------------------------------------------------------------------------------------------
# the paper's numbers


def reference_path() -> Path:
    """The packaged copy of the paper's numbers (sweeps/reference/paper_tables.csv is the same file)."""
    return Path(str(resources.files("dofnerf.report.reference") / REFERENCE_CSV))


def load_reference(path: Optional[str | Path] = None) -> dict[tuple[int, str, str, str], dict[str, float]]:
    """(table, scene, backbone, row) -> {psnr, ssim, lpips} from a CSV in the paper_tables.csv format."""
    path = Path(path) if path is not None else reference_path()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DofnerfError(f"reference={path}: cannot read ({exc.strerror or exc})") from None
    out = {}
    for lineno, row in enumerate(csv.DictReader(io.StringIO(text)), start=2):
        try:
            if row["method"] == "baseline":
                model = ROW_BASELINE
            else:
                flags = (row["learn_aperture"] == "1", row["learn_focus"] == "1")
                model = next(k for k, v in ROW_FLAGS.items() if v == flags)
            out[(int(row["table"]), row["scene"], row["backbone"], model)] = {m: float(row[m]) for m in METRICS}
        except (KeyError, ValueError, StopIteration) as exc:
            raise DofnerfError(f"{path}:{lineno}: bad reference row ({type(exc).__name__}: {exc})") from None
    return out


# --------------------------------------------------------------------------------------------------
# table model


@dataclass
class TableRow:
    scene: str
    paper_scene: Optional[str]
    row: str
    backbone: str
    label: str
    ours: dict[str, Optional[float]]
    paper: dict[str, Optional[float]]
    status: str                       # finished | missing
    run_dir: Optional[str] = None
    lpips_note: Optional[str] = None
    steps: Optional[int] = None
    rerun: Optional[str] = None
    bold_ours: set = field(default_factory=set)
    bold_paper: set = field(default_factory=set)
    variant: str = ""                 # the keys that tell this cell from others of its scene, row, backbone

    def diff(self, metric: str) -> Optional[float]:
        a, b = self.ours.get(metric), self.paper.get(metric)
        return None if a is None or b is None else a - b


@dataclass
class Table:
    table: int
    suite: Optional[str]
    rows: list[TableRow]
    show_diff: bool
    problems: list[tuple[Optional[CellKey], str, str]]
    notes: list[str]
    launch_command: Optional[str]
    varying_keys: list[str] = field(default_factory=list)
    findings: list = field(default_factory=list)  # dofnerf.report.findings.Finding, set by the report step


def _finite(value: Any) -> Optional[float]:
    if value is None or isinstance(value, bool):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def build_table(runs: TableRuns, reference: dict) -> Table:
    """Rows in the supplement's order (expected scenes first, then any extra) with bold flags."""
    table = runs.table
    suite = runs.suite
    scene_map = dict(runs.report_info.get("paper_scenes") or {})
    keys: list[CellKey] = [c.key for c in runs.expected if c.key is not None]
    keys += [k for k in runs.runs if k not in keys]
    if not runs.expected and suite == "paper":
        # cells could not be enumerated (e.g. a missing plugin): the paper's rows stand in
        keys += [CellKey(scene, row, backbone) for (t, scene, backbone, row) in reference
                 if t == table and CellKey(scene, row, backbone) not in keys]
    commands = {key: cmd for key, _status, cmd in runs.problems if key is not None}
    scenes: list[str] = []
    for key in keys:
        if key.scene not in scenes:
            scenes.append(key.scene)
    order = ROW_ORDER.get(table, ("baseline", "both"))
    rows: list[TableRow] = []
    for scene in scenes:
        scene_keys = sorted((k for k in keys if k.scene == scene),
                            key=lambda k: (k.variant, order.index(k.row) if k.row in order else len(order),
                                           k.backbone, k.row))
        block = []
        for key in scene_keys:
            paper_scene = scene if suite != "bench" else scene_map.get(scene)
            # the paper's numbers are the released method's: a released row shows its dofnerf row's numbers
            ref_row = "both" if key.row == "released" else key.row.removeprefix("released_")
            ref_backbone = REFERENCE_BACKBONE.get(key.backbone, key.backbone)
            ref = reference.get((table, paper_scene, ref_backbone, ref_row)) if paper_scene else None
            run = runs.runs.get(key)
            ours: dict[str, Optional[float]] = {m: None for m in METRICS}
            label = (BACKBONE_LABELS.get(key.backbone, key.backbone) if key.row == ROW_BASELINE
                     else ROW_LABELS.get(key.row, "ours"))
            row = TableRow(scene=scene, paper_scene=paper_scene, row=key.row, backbone=key.backbone,
                           label=label + (f" [{key.variant}]" if key.variant else ""),
                           ours=ours, paper=dict(ref) if ref else {m: None for m in METRICS},
                           status="missing", rerun=commands.get(key), variant=key.variant)
            if run is not None and run.metrics is not None:
                scores = run.metrics.metrics
                row.ours = {m: _finite(getattr(scores, m)) for m in METRICS}
                row.status = "finished"
                row.run_dir = str(run.path.parent)
                row.lpips_note = scores.lpips_note
                row.steps = run.metrics.steps
            block.append(row)
        for metric in METRICS:
            _mark_best(block, metric, "ours", "bold_ours")
            _mark_best(block, metric, "paper", "bold_paper")
        rows.extend(block)
    return Table(table=table, suite=suite, rows=rows, show_diff=suite != "bench", problems=list(runs.problems),
                 notes=list(runs.notes), launch_command=runs.launch_command,
                 varying_keys=summarise_keys(runs.varying_keys))


def _mark_best(block: Sequence[TableRow], metric: str, side: str, flag: str) -> None:
    values = [(getattr(r, side).get(metric), r) for r in block]
    present = [(v, r) for v, r in values if v is not None]
    if len(present) < 2:
        return
    best = max(v for v, _ in present) if HIGHER_IS_BETTER[metric] else min(v for v, _ in present)
    for value, row in present:
        if value == best:
            getattr(row, flag).add(metric)


# --------------------------------------------------------------------------------------------------
# formatting


def fmt(value: Optional[float], metric: str, *, missing: str = MISSING, signed: bool = False) -> str:
    if value is None:
        return missing
    text = f"{value:+.{DECIMALS[metric]}f}" if signed else f"{value:.{DECIMALS[metric]}f}"
    return text


def _ours_cell(row: TableRow, metric: str) -> str:
    """Our value; LPIPS of a finished run that could not be computed is n/a (never 0)."""
    if row.status != "finished":
        return MISSING
    return fmt(row.ours[metric], metric, missing=NOT_AVAILABLE)


def _flag_mark(row: TableRow, index: int, marks: tuple[str, str, str]) -> str:
    if row.row == ROW_BASELINE:
        return marks[2]
    return marks[0] if ROW_FLAGS[row.row][index] else marks[1]


def _columns(table: Table) -> list[str]:
    cols = ["Scene", "Model"]
    if table.table == 6:
        cols += ["Aperture", "Focus"]
    cols += [f"{METRIC_LABELS[m]}" for m in METRICS]
    cols += [f"paper {METRIC_LABELS[m]}" for m in METRICS]
    if table.show_diff:
        cols += [f"Δ{METRIC_LABELS[m]}" for m in METRICS]
    return cols


def table_title(table: Table) -> str:
    suite = {"bench": "built-in benchmark scenes", "paper": "paper protocol"}.get(table.suite or "", "suite unknown")
    return f"Table {table.table}: {TITLES.get(table.table, '')} ({suite})"


def _metric_cells(row, table, bold) -> list[str]:
    """Our metrics, the paper's and (if shown) the differences of one row, best ones through ``bold``
    (the Markdown and LaTeX renderers differ only in how they embolden)."""
    cells = []
    for metric in METRICS:
        text = _ours_cell(row, metric)
        cells.append(bold(text) if metric in row.bold_ours else text)
    for metric in METRICS:
        text = fmt(row.paper[metric], metric)
        cells.append(bold(text) if metric in row.bold_paper else text)
    if table.show_diff:
        cells += [fmt(row.diff(m), m, signed=True) for m in METRICS]
    return cells


def render_markdown(table: Table) -> str:
    """The table as GitHub Markdown, followed by notes and the missing / failed cells."""
    lines = [f"## {table_title(table)}", ""]
    if table.suite == "bench":
        lines += ["Built-in scenes; the paper columns show the paper scene each one stands in for (in brackets). "
                  "Different scenes, so no difference is computed.", ""]
    else:
        lines += ["Δ = ours - paper. Best per scene in bold (highest PSNR / SSIM, lowest LPIPS).", ""]
    cols = _columns(table)
    lines.append("| " + " | ".join(cols) + " |")
    lines.append("|" + "|".join(["---"] * 2 + (["---"] * 2 if table.table == 6 else []) + ["---:"] * (len(cols) - 2 - (2 if table.table == 6 else 0))) + "|")
    previous = None
    for row in table.rows:
        scene = row.scene if row.scene != previous else ""
        if scene and table.suite == "bench" and row.paper_scene:
            scene = f"{row.scene} ({row.paper_scene})"
        previous = row.scene
        cells = [scene, row.label]
        if table.table == 6:
            cells += [_flag_mark(row, 0, ("✓", "✗", "—")), _flag_mark(row, 1, ("✓", "✗", "—"))]
        cells += _metric_cells(row, table, lambda text: f"**{text}**")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    if table.varying_keys:
        lines += [f"Keys that vary between cells: {', '.join(table.varying_keys)}.", ""]
    gains = gain_summary(table)
    if gains:
        lines += gains + [""]
    lines += render_findings(table.findings)
    notes = sorted({r.lpips_note for r in table.rows if r.status == "finished" and r.ours["lpips"] is None and r.lpips_note})
    for note in notes:
        lines.append(f"LPIPS n/a: {note}")
    for note in table.notes:
        lines.append(f"Note: {note}")
    if notes or table.notes:
        lines.append("")
    lines += render_problems(table)
    return "\n".join(lines).rstrip() + "\n"


def gain_summary(table: Table) -> list[str]:
    """Mean over scenes of (row - baseline) per metric, ours and the paper's, for each non-baseline row."""
    out = []
    rows_by_scene: dict[tuple[str, str], dict[str, TableRow]] = {}
    for row in table.rows:
        rows_by_scene.setdefault((row.scene, row.variant), {})[row.row] = row
    for (scene, variant), block in rows_by_scene.items():
        # a variant without its own baseline compares with the scene's plain baseline
        if ROW_BASELINE not in block and ROW_BASELINE in rows_by_scene.get((scene, ""), {}):
            block[ROW_BASELINE] = rows_by_scene[(scene, "")][ROW_BASELINE]
    present = {row.row for row in table.rows if row.status == "finished"}
    for model in ROW_ORDER.get(table.table, ("baseline", "both"))[1:]:
        if model not in present and model.startswith("released"):
            continue  # the released trainer's rows appear when the sweep ran them
        parts = []
        for metric in METRICS:
            ours = [s[model].ours[metric] - s[ROW_BASELINE].ours[metric] for s in rows_by_scene.values()
                    if model in s and ROW_BASELINE in s and s[model].ours[metric] is not None
                    and s[ROW_BASELINE].ours[metric] is not None]
            paper = [s[model].paper[metric] - s[ROW_BASELINE].paper[metric] for s in rows_by_scene.values()
                     if model in s and ROW_BASELINE in s and s[model].paper[metric] is not None
                     and s[ROW_BASELINE].paper[metric] is not None]
            o = fmt(sum(ours) / len(ours), metric, signed=True) if ours else NOT_AVAILABLE
            p = fmt(sum(paper) / len(paper), metric, signed=True) if paper else NOT_AVAILABLE
            parts.append(f"{METRIC_LABELS[metric]} {o} (paper {p}, {len(ours)} scene(s))")
        out.append(f"Mean gain of {model} over the baseline: " + "; ".join(parts))
    return out


def row_label(key: CellKey) -> str:
    """Human name of a cell: ``room / NeRF``, ``room / ours (aperture only)``, ``room / ours [train.lr=0.001]``."""
    variant = f" [{key.variant}]" if key.variant else ""
    if key.row == ROW_BASELINE:
        return f"{key.scene} / {BACKBONE_LABELS.get(key.backbone, key.backbone)}{variant}"
    base_row = key.row.removeprefix("released_") if key.row != "released" else "both"
    detail = {"both": "", "aperture_only": " (aperture only)", "focus_only": " (focus only)"}.get(base_row, f" ({base_row})")
    backbone = "" if key.backbone == "nerf" else f", {key.backbone} backbone"
    who = "released" if key.row.startswith("released") else "ours"
    return f"{key.scene} / {who}{detail}{backbone}{variant}"


def render_problems(table: Table) -> list[str]:
    if not table.problems:
        return ["All cells finished."]
    lines = [f"### Missing or failed cells ({len(table.problems)})", ""]
    for key, status, command in table.problems:
        what = row_label(key) if key is not None else "the whole table"
        lines.append(f"- {what}: {status}")
        if command:
            lines += ["", "  ```", f"  {command}", "  ```"]
    if table.launch_command:
        lines += ["", "Rerun the whole table (finished cells are skipped):", "", "```", table.launch_command, "```"]
    return lines


def _latex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("_", r"\_"), ("%", r"\%"), ("&", r"\&"), ("#", r"\#")):
        text = text.replace(a, b)
    return text


def render_latex(table: Table) -> str:
    """A tabular in the supplement's layout (booktabs); multirow-free, scene on its first row."""
    flag_cols = 2 if table.table == 6 else 0
    metric_cols = len(METRICS) * (3 if table.show_diff else 2)
    spec = "ll" + "c" * flag_cols + "r" * metric_cols
    head = ["Scene", "Model"] + (["Aperture", "Focus"] if flag_cols else [])
    arrows = {m: ("$(\\uparrow)$" if HIGHER_IS_BETTER[m] else "$(\\downarrow)$") for m in METRICS}
    head += [METRIC_LABELS[m] + arrows[m] for m in METRICS]
    head += [f"paper {METRIC_LABELS[m]}" for m in METRICS]
    if table.show_diff:
        head += [f"$\\Delta${METRIC_LABELS[m]}" for m in METRICS]
    lines = [
        f"% {table_title(table)}; generated by dofnerf-report",
        f"\\begin{{tabular}}{{{spec}}}",
        "\\toprule",
        " & ".join(head) + " \\\\",
        "\\midrule",
    ]
    previous = None
    for row in table.rows:
        if previous is not None and row.scene != previous:
            lines.append("\\midrule")
        scene = _latex_escape(row.scene if row.scene != previous else "")
        if scene and table.suite == "bench" and row.paper_scene:
            scene += f" ({_latex_escape(row.paper_scene)})"
        previous = row.scene
        cells = [scene, _latex_escape(row.label)]
        if flag_cols:
            cells += [_flag_mark(row, 0, ("\\checkmark", "$\\times$", "--")), _flag_mark(row, 1, ("\\checkmark", "$\\times$", "--"))]
        cells += _metric_cells(row, table, lambda text: f"\\textbf{{{text}}}")
        lines.append(" & ".join(cells) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}", ""]
    return "\n".join(lines)


CSV_COLUMNS = ["table", "suite", "scene", "paper_scene", "model", "backbone", "row", "variant", "learn_aperture", "learn_focus",
               "status", "psnr", "ssim", "lpips", "paper_psnr", "paper_ssim", "paper_lpips", "diff_psnr", "diff_ssim",
               "diff_lpips", "lpips_note", "steps", "run_dir", "rerun"]


def render_csv(table: Table) -> str:
    """One line per (scene, model); null LPIPS of a finished run is ``n/a``, a missing cell is empty."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in table.rows:
        flags = ROW_FLAGS.get(row.row) if row.row != ROW_BASELINE else None
        record: dict[str, Any] = {
            "table": table.table, "suite": table.suite or "", "scene": row.scene, "paper_scene": row.paper_scene or "",
            "model": row.label, "backbone": row.backbone, "row": row.row, "variant": row.variant,
            "learn_aperture": "" if flags is None else int(flags[0]), "learn_focus": "" if flags is None else int(flags[1]),
            "status": row.status, "lpips_note": row.lpips_note or "", "steps": row.steps if row.steps is not None else "",
            "run_dir": row.run_dir or "", "rerun": row.rerun or "",
        }
        for metric in METRICS:
            if row.status == "finished":
                record[metric] = fmt(row.ours[metric], metric, missing=NOT_AVAILABLE)
            else:
                record[metric] = ""
            record[f"paper_{metric}"] = fmt(row.paper[metric], metric, missing="")
            record[f"diff_{metric}"] = fmt(row.diff(metric), metric, missing="", signed=True) if table.show_diff else ""
        writer.writerow(record)
    return buffer.getvalue()


def write_table(table: Table, out_dir: str | Path) -> list[Path]:
    """Write tab<N>.md, tab<N>.tex and tab<N>.csv atomically; return the paths."""
    out_dir = Path(out_dir)
    stem = f"tab{table.table}"
    return [
        atomic_write_text(out_dir / f"{stem}.md", render_markdown(table)),
        atomic_write_text(out_dir / f"{stem}.tex", render_latex(table)),
        atomic_write_text(out_dir / f"{stem}.csv", render_csv(table)),
    ]
