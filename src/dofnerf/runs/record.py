"""metrics.json, typed: :class:`MetricsRecord` is written once by a finished run (and rewritten by
``dofnerf-eval``), and read by eval, the main job and the report.

The file's keys, in this order (existing runs and reports read them)::

    schema, status, identity{dataset, data_config, scene, train_mix, backbone, method, lens_row,
    learn_aperture, learn_focus, profile, experiment, seed, git_commit, config_hash, run_dir}, config,
    metrics{psnr, ssim, lpips, lpips_net, lpips_note}, views, steps, wall_seconds, train_seconds,
    lens_search_seconds, probe_seconds, timing_ms, render_seconds_per_image, field_evals_per_ray,
    peak_memory_mb, device, threads, scatter_backend, curve, lens, reference [, reused_from]

``scatter_backend``: which implementation ran the DoF-NeRF scatter (``native``, the compiled kernel, or
``torch``; None for a run without the DoF plug-in), since it sets the joint step's cost.

``reference``: what the held-out views were scored against: ``{sharp, source}``, and when they have
no sharp reference (``sharp: false``, shallow-DoF photos) a ``note`` and ``refocused`` scores (see
:mod:`dofnerf.runs.refocus`).

Its presence in a run folder means the run finished (it is written last, atomically). A file written by
an older version may lack keys: they read as None.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from dofnerf.errors import DataError
from dofnerf.io import atomic_write_json

#: The file a finished run writes last.
METRICS_FILE = "metrics.json"
#: Version of the metrics.json layout.
SCHEMA_VERSION = 1


@dataclass
class RunIdentity:
    """metrics.json ``identity``: what the run is (the report matches cells by it)."""

    dataset: Optional[str] = None
    data_config: Optional[str] = None
    scene: Optional[str] = None
    train_mix: Optional[str] = None
    backbone: Optional[str] = None
    method: Optional[str] = None
    lens_row: Optional[str] = None
    learn_aperture: Optional[bool] = None
    learn_focus: Optional[bool] = None
    profile: Optional[str] = None
    experiment: Optional[str] = None
    seed: Optional[int] = None
    git_commit: Optional[str] = None
    config_hash: Optional[str] = None
    run_dir: Optional[str] = None


@dataclass
class Scores:
    """metrics.json ``metrics``: mean all-in-focus scores over the test views (None: not computed)."""

    psnr: Optional[float] = None
    ssim: Optional[float] = None
    lpips: Optional[float] = None
    lpips_net: Optional[str] = None
    lpips_note: Optional[str] = None


@dataclass
class MetricsRecord:
    """The content of metrics.json (see the module docstring for the layout)."""

    schema: int = SCHEMA_VERSION
    status: str = "finished"
    identity: RunIdentity = field(default_factory=RunIdentity)
    config: Optional[dict] = None
    metrics: Scores = field(default_factory=Scores)
    views: list = field(default_factory=list)
    steps: Optional[int] = None
    wall_seconds: Optional[float] = None
    train_seconds: Optional[float] = None
    lens_search_seconds: Optional[float] = None
    """the lens initialisation at the switch to the joint phase (part of ``train_seconds``)"""
    probe_seconds: Optional[float] = None
    """the scatter cost probe's paired timings (measurement, not training: excluded from ``train_seconds``)"""
    timing_ms: dict = field(default_factory=dict)
    render_seconds_per_image: Optional[float] = None
    field_evals_per_ray: Optional[float] = None
    peak_memory_mb: Optional[float] = None
    device: Optional[str] = None
    threads: Optional[int] = None
    scatter_backend: Optional[str] = None
    """``native`` or ``torch``: the scatter implementation of a DoF-NeRF run (None without the plug-in)"""
    curve: list = field(default_factory=list)
    lens: Optional[dict] = None
    reference: Optional[dict] = None
    reused_from: Optional[str] = None
    """set when the run was copied from a finished twin of the same config hash (written only then)"""

    def to_dict(self) -> dict:
        """The JSON object, keys in the documented order (``reused_from`` only when set)."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "reused_from" and value is None:
                continue
            out[f.name] = dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "MetricsRecord":
        """A record from a parsed metrics.json; missing keys read as None (or empty), unknown keys are
        ignored. Raises DataError when ``data`` is not a JSON object."""
        if not isinstance(data, dict):
            raise DataError(f"metrics.json holds a {type(data).__name__}, expected an object")
        known = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        values["identity"] = _sub(RunIdentity, data.get("identity"))
        values["metrics"] = _sub(Scores, data.get("metrics"))
        for name in ("views", "curve"):
            values[name] = list(values.get(name) or [])
        values["timing_ms"] = dict(values.get("timing_ms") or {})
        return cls(**values)

    @classmethod
    def read(cls, path: str | Path) -> "MetricsRecord":
        """Read ``path`` (a metrics.json, or a run folder holding one); DataError naming the file when
        it is missing or unreadable."""
        path = Path(path)
        if path.is_dir():
            path = path / METRICS_FILE
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise DataError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
        return cls.from_dict(data)

    def write(self, run_dir: str | Path) -> Path:
        """Write ``<run_dir>/metrics.json`` atomically (NaN / inf become null)."""
        return atomic_write_json(Path(run_dir) / METRICS_FILE, self.to_dict())


def _sub(kind: type, data: Any):
    """A ``kind`` dataclass from a sub-object of metrics.json (missing keys None, unknown ones ignored)."""
    if not isinstance(data, dict):
        return kind()
    known = {f.name for f in dataclasses.fields(kind)}
    return kind(**{k: v for k, v in data.items() if k in known})
