"""Collect a sweep's results: every cell's metrics.json, the cells the sweep config expects, and what
is missing (with the exact command that reruns each missing cell).

A sweep directory is what ``dofnerf-train +sweep=<suite>/tab<N>`` writes::

    <output_root>/sweeps/<suite>/tab<N>/multirun.yaml            Hydra's record of the sweep
    <output_root>/sweeps/<suite>/tab<N>/<run_name>/metrics.json  one per finished cell

``multirun.yaml`` names the sweep config (``hydra.runtime.choices.sweep``), the command-line overrides
it was launched with and the working directory, so the expected cells are recomputed exactly as
Hydra's basic sweeper expands them (:func:`expand_sweep`) and a missing cell's rerun command is the
launch command narrowed to that cell: rerunning it writes into the same deterministic cell folder,
and finished cells are skipped by ``dofnerf-train``.

A cell is identified by :class:`CellKey` (scene, row, backbone), computed the same way from a
metrics.json identity (:func:`key_from_identity`) and from a composed cell config
(:func:`key_from_config`), so results are matched to cells even if the folder was moved.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Sequence

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf

from dofnerf.config import compose, config_hash, flatten_config, group_choice, hashed_config
from dofnerf.errors import DofnerfError
from dofnerf.report.reference import TABLES
from dofnerf.runs.record import METRICS_FILE, MetricsRecord, RunIdentity

MULTIRUN_FILE = "multirun.yaml"
SUITES = ("paper", "bench")
TABLE_DIR_PATTERN = re.compile(r"^tab(\d+)$")
TRAIN_COMMAND = "dofnerf-train"

ROW_BASELINE = "baseline"
ROW_DOF = "both"
ROWS_BY_FLAGS = {(True, True): "both", (True, False): "aperture_only", (False, True): "focus_only", (False, False): "neither"}
"""Model row of a DoF run from its (learn_aperture, learn_focus) flags; Tables 2-5 use ``both``."""
PAPER_METHOD = "dof_paper"
"""The method that runs DoF-NeRF as the released trainer does; its rows are ``released`` (both
learnable) and ``released_<row>`` (Table 6 rows)."""
ROW_RELEASED = "released"


@dataclass(frozen=True, order=True)
class CellKey:
    """What a table cell is: the scene, the model row (baseline | both | aperture_only | focus_only),
    the backbone, and ``variant``: the values of the keys that tell apart cells of the same scene, row
    and backbone (a sweep over ``train.lr`` on top of a table gives ``train.lr=0.001`` and
    ``train.lr=0.005``; empty when the scene, row and backbone say it all)."""

    scene: str
    row: str
    backbone: str
    variant: str = ""

    @property
    def base(self) -> "CellKey":
        """The key without its variant."""
        return CellKey(self.scene, self.row, self.backbone)


@dataclass
class Run:
    """One run folder found under a table directory."""

    path: Path                       # the metrics.json (or the run folder when it is missing)
    metrics: Optional[MetricsRecord]  # its metrics.json; None when unreadable
    key: Optional[CellKey]
    status: str                      # finished | failed | unreadable
    note: str = ""

    @property
    def config_hash(self) -> Optional[str]:
        return self.metrics.identity.config_hash if self.metrics is not None else None

    @property
    def config(self) -> Optional[dict]:
        """The run's resolved training config (metrics.json ``config``; None for older runs)."""
        return self.metrics.config if self.metrics is not None else None


@dataclass
class ExpectedCell:
    """One cell of a sweep: its job overrides (as Hydra launches it), folder and key."""

    overrides: list[str]
    key: Optional[CellKey]
    run_dir: Optional[Path]
    command: str
    config_hash: Optional[str] = None
    config: Optional[dict] = None


@dataclass
class TableRuns:
    """Everything known about one table of one suite."""

    table: int
    suite: Optional[str]
    sweep_name: Optional[str]
    table_dir: Path
    report_info: dict = field(default_factory=dict)        # the sweep config's `report` node
    expected: list[ExpectedCell] = field(default_factory=list)
    runs: dict[CellKey, Run] = field(default_factory=dict)   # finished runs by key
    problems: list[tuple[Optional[CellKey], str, str]] = field(default_factory=list)  # (key, status, command)
    extra: list[Run] = field(default_factory=list)           # finished runs the sweep did not expect
    notes: list[str] = field(default_factory=list)
    launch_command: Optional[str] = None
    varying_keys: list[str] = field(default_factory=list)     # config keys whose values differ between cells


# --------------------------------------------------------------------------------------------------
# keys


def row_from_flags(method: str, learn_aperture: Any, learn_focus: Any) -> str:
    """Model row from the method name and (for DoF) the learn flags: ``baseline``, ``both``,
    ``aperture_only``, ``focus_only`` (dofnerf's method), ``released`` / ``released_<row>`` (method
    dof_paper)."""
    if method not in ("dof", PAPER_METHOD):
        return ROW_BASELINE
    row = ROWS_BY_FLAGS[(bool(learn_aperture), bool(learn_focus))]
    if method == PAPER_METHOD:
        return ROW_RELEASED if row == ROW_DOF else f"{ROW_RELEASED}_{row}"
    return row


def key_from_identity(identity: RunIdentity) -> CellKey:
    """CellKey of a metrics.json ``identity`` block."""
    for name in ("scene", "method", "backbone"):
        if getattr(identity, name) is None:
            raise DofnerfError(f"metrics.json identity has no '{name}'")
    return CellKey(
        scene=str(identity.scene),
        row=row_from_flags(str(identity.method), identity.learn_aperture, identity.learn_focus),
        backbone=str(identity.backbone),
    )


def key_from_config(cfg: DictConfig) -> CellKey:
    """CellKey of a composed training config (Hydra choices resolved)."""
    dof = bool(cfg.method.dof)
    method = str(cfg.method.name) if dof and str(cfg.method.name) == PAPER_METHOD else ("dof" if dof else str(cfg.method.name))
    return CellKey(
        scene=str(cfg.data.scene),
        row=row_from_flags(method, cfg.lens.learn_aperture if dof else None, cfg.lens.learn_focus if dof else None),
        backbone=group_choice(cfg, "backbone"),
    )


# --------------------------------------------------------------------------------------------------
# finding runs


def find_metrics(root: str | Path) -> list[Path]:
    """Every ``metrics.json`` under ``root`` (hidden folders skipped), sorted."""
    root = Path(root)
    found = []
    for path in root.rglob(METRICS_FILE):
        if any(part.startswith(".") for part in path.relative_to(root).parts[:-1]):
            continue
        found.append(path)
    return sorted(found)


def load_run(path: Path) -> Run:
    """Read one metrics.json; an unreadable or unfinished file becomes a Run with that status."""
    try:
        metrics = MetricsRecord.read(path)
        key = key_from_identity(metrics.identity)
    except DofnerfError as exc:
        return Run(path=path, metrics=None, key=None, status="unreadable", note=f"{type(exc).__name__}: {exc}")
    status = str(metrics.status or "finished")
    return Run(path=path, metrics=metrics, key=key, status="finished" if status == "finished" else "failed",
               note="" if status == "finished" else f"status={status}")


def started_run_dirs(table_dir: Path) -> list[Path]:
    """Run folders Hydra created (they hold ``.hydra/``) under ``table_dir``."""
    return sorted(p.parent for p in table_dir.rglob(".hydra") if p.is_dir() and p.parent != table_dir)


# --------------------------------------------------------------------------------------------------
# sweep expansion


def expand_sweep(params: Mapping[str, Any], task_overrides: Sequence[str]) -> list[list[str]]:
    """Job override lists, exactly as Hydra's BasicSweeper builds them.

    ``params`` is the sweep config's ``hydra.sweeper.params``; ``task_overrides`` the command-line
    overrides (a later key replaces an earlier one, so the command line narrows a sweep).
    """
    strings = [f"{k}={v}" for k, v in params.items()] + list(task_overrides)
    parsed = OverridesParser.create().parse_overrides(strings)
    batches = BasicSweeper.split_arguments(parsed, max_batch_size=None)
    return [list(job) for batch in batches for job in batch]


def sweep_config(sweep_name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """The composed config of ``+sweep=<sweep_name>`` with extra overrides (hydra node included)."""
    extra = [o for o in overrides if not _override_key(o) in ("+sweep", "sweep")]
    return compose([f"+sweep={sweep_name}", *extra])


def _override_key(override: str) -> str:
    return override.split("=", 1)[0].strip()


def command_for(overrides: Sequence[str], cwd: Optional[str] = None) -> str:
    """The shell command that runs ``dofnerf-train`` with ``overrides`` (from ``cwd`` if given)."""
    body = " ".join([TRAIN_COMMAND, *(shlex.quote(o) for o in overrides)])
    return f"cd {shlex.quote(str(cwd))} && {body}" if cwd else body


@dataclass
class SweepRecord:
    """What ``multirun.yaml`` says about a launched sweep."""

    sweep_name: Optional[str]
    task_overrides: list[str]
    hydra_overrides: list[str]
    cwd: Optional[str]
    report_info: dict


def read_multirun(path: Path) -> SweepRecord:
    """Parse a sweep folder's ``multirun.yaml`` (without resolving interpolations)."""
    try:
        cfg = OmegaConf.load(path)
    except Exception as exc:  # noqa: BLE001 - a corrupt file is a user-data problem
        raise DofnerfError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    hydra = cfg.get("hydra") or {}
    choices = OmegaConf.select(cfg, "hydra.runtime.choices", default={}) or {}
    task = list(OmegaConf.select(cfg, "hydra.overrides.task", default=[]) or [])
    hydra_ovr = [o for o in (OmegaConf.select(cfg, "hydra.overrides.hydra", default=[]) or [])
                 if not str(o).startswith("hydra.mode=")]
    report = OmegaConf.to_container(cfg.report, resolve=False) if "report" in cfg else {}
    sweep = choices.get("sweep") if hasattr(choices, "get") else None
    if sweep is None:
        sweep = next((_value(o) for o in task if _override_key(o) in ("+sweep", "sweep")), None)
    del hydra
    return SweepRecord(
        sweep_name=str(sweep) if sweep else None,
        task_overrides=[str(o) for o in task],
        hydra_overrides=[str(o) for o in hydra_ovr],
        cwd=OmegaConf.select(cfg, "hydra.runtime.cwd", default=None),
        report_info=dict(report or {}),
    )


def _plain_overrides(overrides: Sequence[str]) -> list[str]:
    """``overrides`` without the swept ones (``key=a,b``, ``key=range(...)``): what composes one config."""
    parser = OverridesParser.create()
    return [o for o in overrides if not parser.parse_override(o).is_sweep_override()]


def _value(override: str) -> str:
    return override.split("=", 1)[1] if "=" in override else ""


def expected_cells(record: SweepRecord, table_dir: Path) -> list[ExpectedCell]:
    """Compose every cell of the recorded sweep: its overrides, key, folder and rerun command.

    Raises DofnerfError naming the sweep when the configs cannot be composed (e.g. a backbone plugin
    that is not installed)."""
    if record.sweep_name is None:
        raise DofnerfError(f"{table_dir}: cannot tell which sweep config made this folder")
    task = list(record.task_overrides)
    if not any(_override_key(o) in ("+sweep", "sweep") for o in task):
        task.insert(0, f"+sweep={record.sweep_name}")
    try:
        base = sweep_config(record.sweep_name, record.hydra_overrides + _plain_overrides(task))
        params = OmegaConf.to_container(base.hydra.sweeper.params, resolve=False) or {}
        jobs = expand_sweep(params, task)
        cells = []
        for job in jobs:
            cfg = sweep_config(record.sweep_name, record.hydra_overrides + job)
            subdir = str(cfg.hydra.sweep.subdir)
            cells.append(ExpectedCell(
                overrides=job,
                key=key_from_config(cfg),
                run_dir=table_dir / subdir,
                command=command_for(record.hydra_overrides + job, record.cwd),
                config_hash=config_hash(cfg),
                config=hashed_config(cfg),
            ))
        assign_variants(cells)
    except DofnerfError:
        raise
    except Exception as exc:  # noqa: BLE001 - Hydra composition errors carry the useful message
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DofnerfError(f"cannot compose the cells of sweep {record.sweep_name}: {first}") from None
    return cells


# --------------------------------------------------------------------------------------------------
# configurations: variants and the keys that vary

#: Most keys of one top-level section listed one by one in "keys that vary"; more print as ``<section>.*``.
VARYING_KEYS_PER_SECTION = 4


def varying_keys(configs: Sequence[Optional[dict]]) -> list[str]:
    """Dotted config keys whose values differ between ``configs`` (None entries ignored), sorted."""
    flat = [flatten_config(c) for c in configs if c is not None]
    if len(flat) < 2:
        return []
    keys = sorted(set().union(*flat))
    missing = object()
    return [k for k in keys if len({repr(f.get(k, missing)) for f in flat}) > 1]


def summarise_keys(keys: Sequence[str]) -> list[str]:
    """``keys`` with each top-level section of more than VARYING_KEYS_PER_SECTION keys folded into
    ``<section>.* (N keys)``."""
    sections: dict[str, list[str]] = {}
    for key in keys:
        sections.setdefault(key.split(".")[0], []).append(key)
    out = []
    for section, members in sections.items():
        if len(members) > VARYING_KEYS_PER_SECTION:
            out.append(f"{section}.* ({len(members)} keys)")
        else:
            out.extend(members)
    return out


def _variant_label(config: Optional[dict], keys: Sequence[str]) -> str:
    flat = flatten_config(config or {})
    return ",".join(f"{k}={flat.get(k, '<absent>')}" for k in keys)


def assign_variants(cells: Sequence[Any]) -> None:
    """Give cells that share a scene, row and backbone a ``variant``: the values of the config keys
    that differ between them (cells: anything with ``key`` and ``config``; changed in place)."""
    groups: dict[CellKey, list[Any]] = {}
    for cell in cells:
        if cell.key is not None:
            groups.setdefault(cell.key.base, []).append(cell)
    for base, members in groups.items():
        if len(members) < 2:
            continue
        keys = varying_keys([m.config for m in members])
        for member in members:
            label = _variant_label(member.config, keys) if keys else ""
            if not label or any(o is not member and o.config == member.config for o in members):
                label = f"h{(getattr(member, 'config_hash', None) or '?')[:8]}" + (f",{label}" if label else "")
            member.key = CellKey(base.scene, base.row, base.backbone, label)


# --------------------------------------------------------------------------------------------------
# tables of a sweep folder


def discover_tables(sweep_dir: str | Path) -> dict[int, Path]:
    """Table number -> folder. ``sweep_dir`` is one table's folder (it holds multirun.yaml and its
    name is tab<N> or its sweep config says ``report.table``) or a suite folder holding tab<N>/."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise DofnerfError(f"sweep_dir={sweep_dir}: folder not found")
    own = _table_number(sweep_dir)
    if own is not None:
        return {own: sweep_dir}
    found = {}
    for child in sorted(sweep_dir.iterdir()):
        if child.is_dir():
            match = TABLE_DIR_PATTERN.match(child.name)
            if match:
                found[int(match.group(1))] = child
    return found


def _table_number(folder: Path) -> Optional[int]:
    multirun = folder / MULTIRUN_FILE
    if multirun.is_file():
        table = read_multirun(multirun).report_info.get("table")
        if table is not None:
            return int(table)
    match = TABLE_DIR_PATTERN.match(folder.name)
    return int(match.group(1)) if match and (multirun.is_file() or find_metrics(folder)) else None


def infer_suite(sweep_dir: Path, records: Iterable[SweepRecord]) -> Optional[str]:
    """The suite (paper | bench) from the launched sweeps, else from the folder names."""
    for record in records:
        suite = record.report_info.get("suite") or (record.sweep_name or "").split("/")[0]
        if suite in SUITES:
            return str(suite)
    for part in (sweep_dir.name, sweep_dir.parent.name):
        if part in SUITES:
            return part
    return None


def collect_table(table: int, table_dir: Path, suite: Optional[str], sibling: Optional[SweepRecord] = None) -> TableRuns:
    """Find the runs of one table, compose its expected cells and list what is missing or failed.

    ``sibling``: the record of another table of the same suite, whose command-line overrides (e.g.
    ``profile=smoke output_root=...``) are reused for a table that was never launched."""
    multirun = table_dir / MULTIRUN_FILE
    if multirun.is_file():
        record = read_multirun(multirun)
    else:
        sweep_name = f"{suite}/tab{table}" if suite else None
        task = [o for o in (sibling.task_overrides if sibling else []) if _override_key(o) not in ("+sweep", "sweep")]
        record = SweepRecord(sweep_name=sweep_name, task_overrides=[f"+sweep={sweep_name}", *task] if sweep_name else [],
                             hydra_overrides=list(sibling.hydra_overrides) if sibling else [],
                             cwd=sibling.cwd if sibling else None, report_info={})
    result = TableRuns(table=table, suite=suite, sweep_name=record.sweep_name, table_dir=table_dir,
                       report_info=dict(record.report_info))
    if record.sweep_name:
        result.launch_command = command_for(record.hydra_overrides + record.task_overrides, record.cwd)
        if not result.report_info:
            try:
                result.report_info = dict(OmegaConf.to_container(sweep_config(record.sweep_name).report, resolve=True))
            except Exception:  # noqa: BLE001 - the table is still reported without it
                pass
    if not multirun.is_file():
        result.notes.append(f"table {table} was not launched ({table_dir} has no {MULTIRUN_FILE})")

    runs = [load_run(p) for p in find_metrics(table_dir)] if table_dir.is_dir() else []
    try:
        result.expected = expected_cells(record, table_dir) if record.sweep_name else []
    except DofnerfError as exc:
        result.notes.append(f"{exc}; only the runs found are reported")
    result.runs = match_runs(result, [r for r in runs if r.status == "finished" and r.key is not None])
    finished = result.runs
    configs = [c.config for c in result.expected] or [r.config for r in finished.values()]
    result.varying_keys = varying_keys(configs)
    started = set(started_run_dirs(table_dir)) if table_dir.is_dir() else set()
    bad_by_dir = {run.path.parent: run for run in runs if run.status != "finished"}
    expected_keys = set()
    for cell in result.expected:
        expected_keys.add(cell.key)
        if cell.key in finished:
            continue
        bad = bad_by_dir.get(cell.run_dir) if cell.run_dir else None
        if bad is not None:
            status = f"failed ({bad.status}: {bad.note})"
        elif cell.run_dir is not None and cell.run_dir in started:
            status = "failed or interrupted (run folder without metrics.json)"
        else:
            status = "not run"
        result.problems.append((cell.key, status, cell.command))
    if result.expected:
        result.extra = [run for key, run in finished.items() if key not in expected_keys]
    for run in runs:
        if run.status != "finished" and not any(run.path.parent == c.run_dir for c in result.expected):
            result.problems.append((run.key, f"{run.status}: {run.path} ({run.note})", result.launch_command or ""))
    if not result.expected and not multirun.is_file():
        result.problems.append((None, "not run (no cell could be listed: see the notes)", result.launch_command or ""))
    if not result.expected and not finished and record.sweep_name is None:
        result.notes.append(f"table {table}: no sweep record and no suite given; pass suite=paper|bench")
    return result


def match_runs(result: TableRuns, finished: Sequence[Run]) -> dict[CellKey, Run]:
    """Finished runs by cell: a run belongs to the expected cell with its config hash (so two runs that
    share a scene, row and backbone but not a configuration are two cells); a run without a recorded
    hash (older metrics.json) to the one expected cell of its scene, row and backbone. Runs the sweep
    did not expect keep their own key (with a variant where they collide). Duplicates are noted."""
    by_hash = {c.config_hash: c for c in result.expected if c.config_hash}
    by_base: dict[CellKey, list[ExpectedCell]] = {}
    for cell in result.expected:
        if cell.key is not None:
            by_base.setdefault(cell.key.base, []).append(cell)
    out: dict[CellKey, Run] = {}
    unexpected: list[Run] = []
    for run in finished:
        cell = by_hash.get(run.config_hash) if run.config_hash else None
        if cell is None and run.config_hash is None and len(by_base.get(run.key.base, [])) == 1:
            cell = by_base[run.key.base][0]
        if cell is None:
            unexpected.append(run)
            continue
        if cell.key in out:
            result.notes.append(f"two finished runs for {cell.key}: kept {out[cell.key].path}, ignored {run.path}")
            continue
        run.key = cell.key
        out[cell.key] = run
    expected_bases = {c.key.base for c in result.expected if c.key is not None}
    taken = {k.base for k in out}
    assign_variants([r for r in unexpected])
    for run in unexpected:
        if run.key.base in expected_bases or run.key.base in taken:
            # another configuration of an expected cell (e.g. launched with extra overrides)
            run.key = CellKey(run.key.scene, run.key.row, run.key.backbone,
                              run.key.variant or f"h{(run.config_hash or '?')[:8]}")
        if run.key in out:
            result.notes.append(f"two finished runs for {run.key}: kept {out[run.key].path}, ignored {run.path}")
            continue
        out[run.key] = run
    return out


def collect(sweep_dir: str | Path, tables: Optional[Sequence[int]] = None, suite: Optional[str] = None) -> list[TableRuns]:
    """Collect the requested tables (default: all five for a suite folder, else the one table)."""
    sweep_dir = Path(sweep_dir)
    found = discover_tables(sweep_dir)
    single = len(found) == 1 and next(iter(found.values())) == sweep_dir
    if tables is None:
        tables = sorted(found) if single else list(TABLES)
    for table in tables:
        if table not in TABLES:
            raise DofnerfError(f"tables={table}: expected table numbers among {', '.join(map(str, TABLES))}")
    if single and any(t not in found for t in tables):
        missing = [t for t in tables if t not in found]
        raise DofnerfError(f"sweep_dir={sweep_dir} is the folder of table {next(iter(found))}, not of table {missing[0]}")
    records = [read_multirun(d / MULTIRUN_FILE) for d in found.values() if (d / MULTIRUN_FILE).is_file()]
    suite = suite or infer_suite(sweep_dir, records)
    if suite is not None and suite not in SUITES:
        raise DofnerfError(f"suite={suite}: expected one of {', '.join(SUITES)}")
    sibling = records[0] if records else None
    return [collect_table(t, found.get(t, sweep_dir / f"tab{t}"), suite, sibling) for t in tables]
