"""``python -m dofnerf.cli.tables`` (what ``make tables`` runs): the five built-in benchmark tables,
one after another, then the report.

Each table is ``dofnerf-train +sweep=bench/tab<N>`` in a subprocess (finished cells are skipped, so
an interrupted ``make tables`` resumes where it stopped), then ``dofnerf-report`` on
``<output_root>/sweeps/bench``. Extra ``key=value`` arguments go to every training sweep, e.g.::

    python -m dofnerf.cli.tables profile=smoke output_root=/tmp/tables    # seconds per cell
    python -m dofnerf.cli.tables tables=3,6 launcher=joblib

``tables=`` picks tables (default 2,3,4,5,6). Table 4 needs the dofnerf-dsnerf plugin; without it the
table is skipped with a notice and the report lists its cells as not run. Exit status: 0 when every
sweep ran, 1 when one failed (the report is written either way), 2 on a user error.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from dofnerf.cli._common import user_errors_exit
from dofnerf.cli.report import run as report
from dofnerf.errors import ConfigError
from dofnerf.plugins import discover_plugins
from dofnerf.report.reference import TABLES

#: Tables whose backbone is a plugin: table -> the plugin's name (skipped with a notice without it).
NEEDS_PLUGIN = {4: "dsnerf"}


def _split(argv: Sequence[str]) -> tuple[list[int], list[str], str]:
    tables = list(TABLES)
    passthrough = []
    output_root = "runs"
    for item in argv:
        key, sep, value = item.partition("=")
        if key == "tables":
            try:
                tables = [int(t) for t in value.split(",") if t]
            except ValueError:
                raise ConfigError(f"tables={value}: expected comma-separated table numbers among 2-6") from None
            bad = [t for t in tables if t not in TABLES]
            if bad:
                raise ConfigError(f"tables={value}: {bad[0]} is not one of {', '.join(map(str, TABLES))}")
            continue
        if not sep:
            raise ConfigError(f"argument {item!r}: expected key=value (a Hydra override)")
        if key.lstrip("+") in ("sweep", "hydra.mode"):
            raise ConfigError(f"argument {item!r}: the sweep is chosen by tables=, not on the command line")
        if key == "output_root":
            output_root = value
        passthrough.append(item)
    return tables, passthrough, output_root


def _installed_backbones() -> set[str]:
    return {p.name for p in discover_plugins()}


def _fmt_seconds(seconds: float) -> str:
    minutes, secs = divmod(int(round(seconds)), 60)
    return f"{minutes}m{secs:02d}s"


@user_errors_exit
def run(argv: Optional[Sequence[str]] = None) -> int:
    tables, passthrough, output_root = _split(list(sys.argv[1:] if argv is None else argv))
    installed = _installed_backbones()
    started = time.perf_counter()
    failed = []
    for number, table in enumerate(tables, start=1):
        plugin = NEEDS_PLUGIN.get(table)
        if plugin and plugin not in installed:
            print(f"[{number}/{len(tables)}] table {table}: skipped, backbone plugin '{plugin}' is not installed "
                  f"(pip install -e plugins/dofnerf-{plugin})", flush=True)
            continue
        command = [sys.executable, "-m", "dofnerf.cli.train", f"+sweep=bench/tab{table}", *passthrough]
        print(f"[{number}/{len(tables)}] table {table}: {' '.join(command[2:])}", flush=True)
        tic = time.perf_counter()
        code = subprocess.call(command)
        took = time.perf_counter() - tic
        status = "done" if code == 0 else f"FAILED (exit {code})"
        print(f"[{number}/{len(tables)}] table {table}: {status} in {_fmt_seconds(took)} "
              f"(total {_fmt_seconds(time.perf_counter() - started)})", flush=True)
        if code != 0:
            failed.append(table)
    sweep_dir = Path(output_root) / "sweeps" / "bench"
    sweep_dir.mkdir(parents=True, exist_ok=True)
    print(f"report: dofnerf-report sweep_dir={sweep_dir}", flush=True)
    report([f"sweep_dir={sweep_dir}", "suite=bench", "tables=" + ",".join(map(str, tables))])
    total = time.perf_counter() - started
    print(f"total time {_fmt_seconds(total)} ({total:.0f} s) for tables {', '.join(map(str, tables))}"
          + (f"; failed: {', '.join(map(str, failed))}" if failed else ""), flush=True)
    return 1 if failed else 0


def main() -> None:
    sys.exit(run())


if __name__ == "__main__":
    main()
