"""The report step: collect a sweep folder, write every table, the cost and lens tables and the plots.

Output folder (default ``<sweep_dir>/report``)::

    index.md                  every table below, one after the other, then cost and lens recovery
    tab<N>.md / .tex / .csv   per table, the supplement's layout with the paper's numbers beside ours
    cost.md / cost.csv        ms per step, s per image, DoF overhead, peak memory, device
    lens.md / lens.csv        learned vs true aperture and focus (scenes with ground truth)
    plots/tab<N>_psnr_vs_time.png, plots/backbone_<name>_psnr_vs_time.png
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

from dofnerf.io import atomic_write_text
from dofnerf.report.collect import TableRuns, collect
from dofnerf.report.cost import cost_rows, lens_rows, render_cost_markdown, render_lens_markdown, write_cost_and_lens
from dofnerf.report.findings import table_findings
from dofnerf.report.plots import plot_backbones, plot_table
from dofnerf.report.tables import Table, build_table, load_reference, render_markdown, write_table


@dataclass
class ReportResult:
    out_dir: Path
    tables: list[Table]
    collected: list[TableRuns]
    files: list[Path] = field(default_factory=list)

    @property
    def missing(self) -> int:
        return sum(len(t.problems) for t in self.tables)


def build_report(sweep_dir: str | Path, out_dir: Optional[str | Path] = None, tables: Optional[Sequence[int]] = None,
                 suite: Optional[str] = None, reference: Optional[str | Path] = None) -> ReportResult:
    """Collect ``sweep_dir`` and write the report into ``out_dir`` (atomically, file by file)."""
    sweep_dir = Path(sweep_dir)
    out = Path(out_dir) if out_dir is not None else sweep_dir / "report"
    ref = load_reference(reference)
    collected = collect(sweep_dir, tables=tables, suite=suite)
    built = [build_table(runs, ref) for runs in collected]
    for table in built:
        table.findings = table_findings(table, built)
    result = ReportResult(out_dir=out, tables=built, collected=collected)
    for table in built:
        result.files += write_table(table, out)
    result.files += write_cost_and_lens(collected, out)
    for runs in collected:
        path = plot_table(runs, out / "plots")
        if path is not None:
            result.files.append(path)
    result.files += plot_backbones(collected, out / "plots")
    summary, images = lens_rows(collected)
    index = [f"# dofnerf report: {sweep_dir}", ""]
    for table in built:
        finished = sum(1 for r in table.rows if r.status == "finished")
        index.append(f"- Table {table.table}: {finished} of {len(table.rows)} cells finished, "
                     f"{len(table.problems)} missing or failed ([md](tab{table.table}.md), [tex](tab{table.table}.tex), "
                     f"[csv](tab{table.table}.csv)){_findings_summary(table)}")
    plots = sorted(p.relative_to(out).as_posix() for p in result.files if p.suffix == ".png")
    index += [""] + [render_markdown(t) for t in built]
    index += [render_cost_markdown(cost_rows(collected)), render_lens_markdown(summary, images)]
    if plots:
        index += ["## PSNR versus wall-clock time", ""] + [f"![{p}]({p})" for p in plots] + [""]
    result.files.append(atomic_write_text(out / "index.md", "\n".join(index)))
    return result


def _findings_summary(table) -> str:
    """``; the paper's findings: 1 of 2 hold`` (empty for a table without findings)."""
    if not table.findings:
        return ""
    held = sum(1 for f in table.findings if f.holds)
    unchecked = sum(1 for f in table.findings if f.holds is None)
    extra = f", {unchecked} not checked" if unchecked else ""
    return f"; the paper's findings: {held} of {len(table.findings)} hold{extra}"
