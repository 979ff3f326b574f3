"""``dofnerf-report``: tables, cost, lens recovery and plots from a sweep folder.

Usage::

    dofnerf-report sweep_dir=runs/sweeps/bench                # a suite: tab2..tab6 (missing ones listed)
    dofnerf-report sweep_dir=runs/sweeps/paper/tab3 out=report/tab3
    dofnerf-report sweep_dir=runs/sweeps/bench tables=3,6 suite=bench reference=my_numbers.csv

Arguments are ``key=value`` (Hydra style): ``sweep_dir`` (required), ``out`` (default
``<sweep_dir>/report``), ``tables`` (comma-separated numbers among 2-6), ``suite`` (paper | bench;
inferred from the sweep records otherwise), ``reference`` (a CSV in the paper_tables.csv format).
A user error prints one ``error: ...`` line and exits with status 2.
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

from dofnerf.cli._common import user_errors_exit
from dofnerf.errors import ConfigError
from dofnerf.report.build import build_report

KEYS = ("sweep_dir", "out", "tables", "suite", "reference")


def parse_args(argv: Sequence[str]) -> dict:
    """key=value arguments -> dict; unknown keys and malformed values raise ConfigError."""
    args: dict = {}
    for item in argv:
        if item in ("-h", "--help"):
            print(__doc__)
            sys.exit(0)
        key, sep, value = item.partition("=")
        key = key.lstrip("+")
        if not sep or key not in KEYS:
            raise ConfigError(f"argument {item!r}: expected key=value with key among {', '.join(KEYS)}")
        args[key] = value
    if not args.get("sweep_dir"):
        raise ConfigError("sweep_dir is not set: dofnerf-report sweep_dir=<folder of a sweep or of a suite>")
    if "tables" in args:
        try:
            args["tables"] = [int(t) for t in str(args["tables"]).replace(" ", "").strip("[]").split(",") if t]
        except ValueError:
            raise ConfigError(f"tables={args['tables']}: expected comma-separated table numbers, e.g. tables=2,3,6") from None
    return args


@user_errors_exit
def run(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(list(sys.argv[1:] if argv is None else argv))
    result = build_report(args["sweep_dir"], args.get("out"), tables=args.get("tables"), suite=args.get("suite"),
                          reference=args.get("reference"))
    for table in result.tables:
        finished = sum(1 for r in table.rows if r.status == "finished")
        print(f"table {table.table}: {finished}/{len(table.rows)} cells finished, {len(table.problems)} missing or failed")
    print(f"report written to {result.out_dir} ({len(result.files)} files; index.md lists everything)")
    return 0


def main() -> None:
    sys.exit(run())


if __name__ == "__main__":
    main()
