"""The paper's qualitative findings, checked on a report's tables: whether each one holds on these scenes.

The supplement's Tables 2-6 show (all-in-focus PSNR, dB):

- Tables 2 and 3 (shallow depth of field): DoF-NeRF above NeRF on every scene, by at least
  :data:`MIN_MEAN_GAIN_DB` on average;
- Table 4 (DS-NeRF backbone): DS-NeRF not below NeRF by more than :data:`MAX_DSNERF_DEFICIT_DB` on
  average (NeRF's cells of the same scenes are taken from the report's other tables, e.g. Table 3,
  whatever backbone they ran: the built-in tables run the depth loss on the grid backbone beside the
  grid's Tables 2, 3, 5 and 6), and DS-NeRF + DoF above DS-NeRF by at least :data:`MIN_MEAN_GAIN_DB`
  on average;
- Table 5 (all-in-focus images): DoF-NeRF within :data:`MAX_AIF_CHANGE_DB` of NeRF on every scene (the
  plug-in does no harm where nothing is out of focus);
- Table 6 (ablation): learning both >= learning either one >= NeRF, on every scene.

Each table is checked on its own backbone (the backbone of its cells: ``nerf`` in the paper's
tables, ``grid`` in the built-in ones). A finding whose cells are missing is reported as not checked
(``holds=None``), never as holding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence

from dofnerf.report.collect import ROW_BASELINE

#: Smallest mean gain (dB) of DoF-NeRF over its backbone for Tables 2, 3 and 4's finding.
MIN_MEAN_GAIN_DB = 1.0
#: Largest mean deficit (dB) of DS-NeRF against NeRF on the same scenes for Table 4's finding.
MAX_DSNERF_DEFICIT_DB = 0.3
#: Largest |DoF-NeRF - NeRF| (dB) on any all-in-focus scene for Table 5's finding.
MAX_AIF_CHANGE_DB = 0.2
#: The DoF row whose findings are checked (dofnerf's method; ``released`` is the released trainer's).
DOF_ROW = "both"


@dataclass(frozen=True)
class Finding:
    """One of the paper's findings on one table: ``holds`` is True / False, None when not checkable."""

    table: int
    claim: str
    holds: Optional[bool]
    detail: str

    def line(self) -> str:
        mark = {True: "holds", False: "DOES NOT HOLD", None: "not checked"}[self.holds]
        return f"- {self.claim}: **{mark}** ({self.detail})"


def _psnr(tables: Sequence, table_number: Optional[int], scene: str, row: str, backbone: str) -> Optional[float]:
    """PSNR of the plain (variant-free) cell (scene, row, backbone), in ``table_number`` or in any table."""
    for table in tables:
        if table_number is not None and table.table != table_number:
            continue
        for r in table.rows:
            if (r.scene, r.row, r.backbone, r.variant) == (scene, row, backbone, "") and r.status == "finished":
                if r.ours.get("psnr") is not None:
                    return float(r.ours["psnr"])
    return None


def _scenes(table) -> list[str]:
    return list(dict.fromkeys(r.scene for r in table.rows))


def table_backbone(table) -> str:
    """The backbone of a table's cells (the most common one; ``nerf`` for a table without cells)."""
    counts: dict[str, int] = {}
    for r in table.rows:
        counts[r.backbone] = counts.get(r.backbone, 0) + 1
    return max(counts, key=lambda b: counts[b]) if counts else "nerf"


def _reference_backbone(tables, table, scene: str) -> Optional[str]:
    """The backbone of the finished NeRF (baseline) cells of ``scene`` in the other tables, when they
    agree on one; None when there are none or several."""
    found = {r.backbone for t in tables if t.table != table.table for r in t.rows
             if r.scene == scene and r.row == ROW_BASELINE and not r.variant and r.status == "finished"}
    return found.pop() if len(found) == 1 else None


def _gains(tables, table, row: str, base_row: str, backbone: str, base_backbone_of: Callable[[str], Optional[str]],
           base_table: Optional[int]) -> tuple[dict[str, float], list[str]]:
    """{scene: PSNR(row) - PSNR(base)} over the table's scenes, and the scenes missing a cell; the base
    cell of a scene is of backbone ``base_backbone_of(scene)`` (None: no base cell)."""
    gains, missing = {}, []
    for scene in _scenes(table):
        a = _psnr(tables, table.table, scene, row, backbone)
        base_backbone = base_backbone_of(scene)
        b = None if base_backbone is None else _psnr(tables, base_table, scene, base_row, base_backbone)
        if a is None or b is None:
            missing.append(scene)
        else:
            gains[scene] = a - b
    return gains, missing


def _fmt(gains: dict[str, float]) -> str:
    return ", ".join(f"{scene} {gain:+.2f} dB" for scene, gain in gains.items()) or "no scene"


def _mean(values) -> float:
    values = list(values)
    return sum(values) / len(values)


def _gain_finding(tables, table, backbone: str, name: str, base_name: str, *, every_scene: bool = True) -> Finding:
    gains, missing = _gains(tables, table, DOF_ROW, ROW_BASELINE, backbone, lambda _scene: backbone, table.table)
    where = " on every scene," if every_scene else ""
    claim = f"{name} above {base_name}{where} by >= {MIN_MEAN_GAIN_DB:+.1f} dB on average"
    if missing or not gains:
        return Finding(table.table, claim, None, f"cells missing for {', '.join(missing) or 'every scene'}")
    mean = _mean(gains.values())
    holds = (all(g > 0 for g in gains.values()) or not every_scene) and mean >= MIN_MEAN_GAIN_DB
    return Finding(table.table, claim, holds, f"mean {mean:+.2f} dB; {_fmt(gains)}")


def table_findings(table, tables: Sequence) -> list[Finding]:
    """The findings of ``table`` (a :class:`dofnerf.report.tables.Table`); ``tables``: every table of the
    report (Table 4 takes NeRF's cells from them)."""
    n = table.table
    backbone = table_backbone(table)
    if n in (2, 3):
        return [_gain_finding(tables, table, backbone, "DoF-NeRF", "NeRF")]
    if n == 4:
        out = []
        claim = f"DS-NeRF not below NeRF by more than {MAX_DSNERF_DEFICIT_DB:.1f} dB on average"
        gains, missing = _gains(tables, table, ROW_BASELINE, ROW_BASELINE, backbone,
                                lambda scene: _reference_backbone(tables, table, scene), None)
        if missing or not gains:
            out.append(Finding(n, claim, None, f"NeRF or DS-NeRF cells missing for {', '.join(missing) or 'every scene'}"))
        else:
            mean = _mean(gains.values())
            out.append(Finding(n, claim, mean >= -MAX_DSNERF_DEFICIT_DB, f"mean {mean:+.2f} dB; {_fmt(gains)}"))
        out.append(_gain_finding(tables, table, backbone, "DS-NeRF + DoF", "DS-NeRF", every_scene=False))
        return out
    if n == 5:
        gains, missing = _gains(tables, table, DOF_ROW, ROW_BASELINE, backbone, lambda _scene: backbone, n)
        claim = f"|DoF-NeRF - NeRF| <= {MAX_AIF_CHANGE_DB:.1f} dB on every all-in-focus scene"
        if missing or not gains:
            return [Finding(n, claim, None, f"cells missing for {', '.join(missing) or 'every scene'}")]
        return [Finding(n, claim, all(abs(g) <= MAX_AIF_CHANGE_DB for g in gains.values()), _fmt(gains))]
    if n == 6:
        claim = "both >= aperture only and focus only >= NeRF, on every scene"
        details, holds, missing = [], True, []
        for scene in _scenes(table):
            values = {row: _psnr(tables, n, scene, row, backbone)
                      for row in (ROW_BASELINE, "aperture_only", "focus_only", "both")}
            if any(v is None for v in values.values()):
                missing.append(scene)
                continue
            ok = (values["both"] >= max(values["aperture_only"], values["focus_only"])
                  and min(values["aperture_only"], values["focus_only"]) >= values[ROW_BASELINE])
            holds = holds and ok
            details.append(f"{scene}: NeRF {values[ROW_BASELINE]:.2f}, aperture {values['aperture_only']:.2f}, "
                           f"focus {values['focus_only']:.2f}, both {values['both']:.2f}")
        if missing:
            return [Finding(n, claim, None, f"cells missing for {', '.join(missing)}")]
        return [Finding(n, claim, holds, "; ".join(details))]
    return []


def render_findings(findings: Sequence[Finding]) -> list[str]:
    """Markdown lines: a heading and one line per finding (nothing without findings)."""
    if not findings:
        return []
    return ["The paper's findings on these scenes (all-in-focus PSNR):", ""] + [f.line() for f in findings] + [""]
