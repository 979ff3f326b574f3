"""``dofnerf-render run_dir=<run>``: controllable depth of field from novel viewpoints
(:func:`dofnerf.render.render_run`; ``dofnerf-render --help`` lists the keys)."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from dofnerf.cli._common import prepare_hydra, run_hydra_app, user_errors_exit
from dofnerf.render import render_run


@hydra.main(config_path="../conf", config_name="render", version_base="1.3")
@user_errors_exit
def _app(cfg: DictConfig) -> None:
    out = render_run(cfg)
    print(f"renders written to {out}")


def pixel_override(argv: list[str]) -> list[str]:
    """``focus_at=x,y`` -> ``focus_at=[x,y]`` (Hydra reads a bare comma list as a sweep)."""
    out = []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if key.lstrip("+") == "focus_at" and sep and "," in value and not value.startswith(("[", "'", '"')):
            arg = f"{key}=[{value}]"
        out.append(arg)
    return out


def main() -> None:
    prepare_hydra()
    sys.argv[1:] = pixel_override(sys.argv[1:])
    run_hydra_app(_app)


if __name__ == "__main__":
    main()
