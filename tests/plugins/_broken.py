"""Helpers: a throwaway broken plugin (config package fine, its _target_ module raises on import)."""

from pathlib import Path

BROKEN_NAME = "broken"
BROKEN_CONF = "dofnerf_broken_conf"
BROKEN_IMPL = "dofnerf_broken_impl"
BROKEN_MESSAGE = "this plugin is broken on purpose"


def write_broken_plugin(root: Path, *, dist_info: bool = False) -> Path:
    """Write the config package and the failing module under ``root``; with ``dist_info`` also a
    ``.dist-info`` folder whose entry point registers it (so a subprocess with PYTHONPATH=root finds it)."""
    pkg = root / BROKEN_CONF
    (pkg / "backbone").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "backbone" / f"{BROKEN_NAME}.yaml").write_text(f"_target_: {BROKEN_IMPL}.Model\nwidth: 4\n")
    (root / f"{BROKEN_IMPL}.py").write_text(f"raise RuntimeError({BROKEN_MESSAGE!r})\n")
    if dist_info:
        info = root / "dofnerf_broken-0.0.1.dist-info"
        info.mkdir()
        (info / "METADATA").write_text("Metadata-Version: 2.1\nName: dofnerf-broken\nVersion: 0.0.1\n")
        (info / "entry_points.txt").write_text(f"[dofnerf.plugins]\n{BROKEN_NAME} = {BROKEN_CONF}\n")
    return root
