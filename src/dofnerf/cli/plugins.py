"""``dofnerf-plugins``: list the discovered backbone plugins and check that each imports.

For every entry point in group ``dofnerf.plugins`` it prints the name, the distribution and its
version, the config package, and the result of :func:`dofnerf.plugins.check_plugin` (the config package
and every ``_target_`` of its ``backbone/*.yaml`` import). Each check runs in a fresh Python process
(in isolation: one plugin's imports cannot hide another's missing dependency), all at once; the
parent's ``sys.path`` is handed to the child. ``--in-process`` checks in this process instead.

Exit status: 0 when every plugin imports, 1 when one does not (the table says which and why).

    dofnerf-plugins            # table
    dofnerf-plugins --json     # one JSON object per line
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from dataclasses import asdict
from typing import Optional, Sequence

from dofnerf.plugins import PluginInfo, check_plugin, discover_plugins

CHECK_TIMEOUT_S = 120
"""Wall-clock limit of one isolated import check (a plugin that hangs on import is reported broken)."""

_CHILD = (
    "import json, sys\n"
    "sys.path[:0] = json.loads(sys.argv[2])\n"
    "from dofnerf.plugins import PluginInfo, check_plugin\n"
    "ok, message = check_plugin(PluginInfo(**json.loads(sys.argv[1])))\n"
    "print(json.dumps({'ok': ok, 'message': message}))\n"
)


def _start_check(info: PluginInfo) -> subprocess.Popen:
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    paths = [p for p in sys.path if p]
    return subprocess.Popen(
        [sys.executable, "-c", _CHILD, json.dumps(asdict(info)), json.dumps(paths)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )


def _finish_check(proc: subprocess.Popen) -> tuple[bool, str]:
    try:
        out, err = proc.communicate(timeout=CHECK_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return False, f"import check did not finish in {CHECK_TIMEOUT_S} s"
    lines = [line for line in out.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (err.strip().splitlines() or ["(no output)"])[-1]
        return False, f"import check crashed (exit {proc.returncode}): {tail}"
    result = json.loads(lines[-1])
    return bool(result["ok"]), str(result["message"])


def check_all(infos: Sequence[PluginInfo], *, isolated: bool = True) -> list[tuple[PluginInfo, bool, str]]:
    """(info, ok, message) for every plugin; isolated checks run concurrently, one process each."""
    if not isolated:
        return [(info, *check_plugin(info)) for info in infos]
    procs = [_start_check(info) for info in infos]
    return [(info, *_finish_check(proc)) for info, proc in zip(infos, procs)]


def format_table(rows: Sequence[tuple[PluginInfo, bool, str]]) -> str:
    header = ("name", "distribution", "version", "config package", "import")
    body = [(i.name, i.distribution, i.version, i.config_package, ("ok" if ok else "BROKEN") + f" ({msg})") for i, ok, msg in rows]
    widths = [max(len(r[c]) for r in [header, *body]) for c in range(4)]
    lines = []
    for row in [header, *body]:
        lines.append("  ".join(cell.ljust(w) for cell, w in zip(row[:4], widths)) + "  " + row[4])
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="dofnerf-plugins", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON object per plugin and line")
    parser.add_argument("--in-process", action="store_true", help="check imports in this process (faster, not isolated)")
    args = parser.parse_args(argv)
    infos = discover_plugins()
    if not infos:
        print("no plugins found in entry-point group dofnerf.plugins (is dofnerf installed?)", file=sys.stderr)
        return 1
    rows = check_all(infos, isolated=not args.in_process)
    if args.json:
        for info, ok, message in rows:
            print(json.dumps({**asdict(info), "ok": ok, "message": message}))
    else:
        print(format_table(rows))
        broken = [info.name for info, ok, _ in rows if not ok]
        if broken:
            print(f"\n{len(broken)} plugin(s) do not import: {', '.join(broken)} "
                  "(they fail only when selected with backbone=<name>)", file=sys.stderr)
    return 0 if all(ok for _, ok, _ in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
