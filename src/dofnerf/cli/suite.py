"""``dofnerf-suite``: the generalisation suite, NeRF vs DoF-NeRF over a seed set of procedural scenes.

    dofnerf-suite seeds=evaluation                 # 10 evaluation scenes x {nerf, grid} x {nerf, dof}
    dofnerf-suite seeds=tuning backbones=grid      # the tuning scenes, grid backbone only
    dofnerf-suite seeds=evaluation report_only=true
    dofnerf-suite seeds=tuning profile=smoke output_root=/tmp/suite   # seconds per cell (a check)

Runs ``dofnerf-train +sweep=suite/<seeds>`` (finished cells are skipped, so an interrupted suite
resumes), then prints the summary (per scene: gain, lens recovery, in-focus decisions, time; per
backbone: mean and worst gain; the grid's time to NeRF's final PSNR; each target PASS / FAIL) and
writes it to ``<output_root>/sweeps/suite/<seeds>/report/suite.{md,csv,json}``. Extra ``key=value``
arguments go to the training sweep. Exit status: 0 when the sweep ran, 1 when it failed, 2 on a user
error. Defaults may be tuned on ``seeds=tuning`` only; docs report ``seeds=evaluation``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from dofnerf.cli._common import user_errors_exit
from dofnerf.errors import ConfigError

SEED_SETS = ("tuning", "evaluation")
BACKBONES = ("nerf", "grid")


def parse_args(argv: Sequence[str]) -> tuple[dict, list[str]]:
    """(suite options, passthrough overrides) from ``key=value`` arguments."""
    options = {"seeds": "evaluation", "backbones": ",".join(BACKBONES), "report_only": False, "output_root": "runs"}
    passthrough = []
    for item in argv:
        if item in ("-h", "--help"):
            print(__doc__)
            sys.exit(0)
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"argument {item!r}: expected key=value")
        if key == "seeds":
            if value not in SEED_SETS:
                raise ConfigError(f"seeds={value}: expected one of {', '.join(SEED_SETS)}")
            options["seeds"] = value
        elif key == "backbones":
            chosen = [b for b in value.split(",") if b]
            bad = [b for b in chosen if b not in BACKBONES]
            if bad or not chosen:
                raise ConfigError(f"backbones={value}: expected a comma-separated subset of {', '.join(BACKBONES)}")
            options["backbones"] = ",".join(chosen)
        elif key == "report_only":
            if value.lower() not in ("true", "false"):
                raise ConfigError(f"report_only={value}: expected true or false")
            options["report_only"] = value.lower() == "true"
        elif key.lstrip("+") in ("sweep", "hydra.mode", "backbone"):
            raise ConfigError(f"argument {item!r}: the sweep is chosen by seeds= and backbones=")
        else:
            if key == "output_root":
                options["output_root"] = value
            passthrough.append(item)
    return options, passthrough


@user_errors_exit
def run(argv: Optional[Sequence[str]] = None) -> int:
    from dofnerf.report.suite import write_suite_report

    options, passthrough = parse_args(list(sys.argv[1:] if argv is None else argv))
    seeds = options["seeds"]
    code = 0
    started = time.perf_counter()
    if not options["report_only"]:
        command = [sys.executable, "-m", "dofnerf.cli.train", f"+sweep=suite/{seeds}",
                   f"backbone={options['backbones']}", *passthrough]
        print(f"suite ({seeds} seeds): {' '.join(command[2:])}", flush=True)
        code = subprocess.call(command)
        print(f"suite sweep {'done' if code == 0 else f'FAILED (exit {code})'} in {time.perf_counter() - started:.0f} s",
              flush=True)
    sweep_dir = Path(options["output_root"]) / "sweeps" / "suite" / seeds
    text, paths = write_suite_report(sweep_dir, title=f"Generalisation suite, {seeds} seeds ({sweep_dir})")
    print(text)
    print(f"written: {', '.join(str(p) for p in paths)}")
    return 1 if code else 0


def main() -> None:
    sys.exit(run())


if __name__ == "__main__":
    main()
