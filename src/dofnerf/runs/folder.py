"""The run folder: its identity (the config hash), and claiming, skipping, resuming and reusing it.

A run folder holds::

    .hydra/                 the composed config (Hydra)
    run_config.json         the configuration it trains ({"config_hash", "config"}; before the first step)
    checkpoints/last.ckpt   resumable checkpoint (written atomically every checkpoint.every_steps)
    logs/                   CSV and TensorBoard logs
    previews/stepNNNNNNN.png  prediction | all-in-focus | disparity at each curve point
    renders/test_NNN.png    final all-in-focus renders of the test views
    metrics.json            written last, atomically: its presence means the run finished
    failed.json             a sweep cell that failed (the error), so reports can list and rerun it

Before any work a run claims its folder (:func:`claim_run_folder`): a finished run of the same
configuration is skipped, a folder of another configuration is refused (``force=true`` overwrites), a
checkpoint of another configuration is never resumed (:func:`check_checkpoint`), and with
``reuse_from`` a finished twin elsewhere (same config hash) is copied instead of trained.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Optional

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from dofnerf.config import (
    CONF_DIR,
    config_differences,
    config_hash,
    describe_differences,
    hashed_config,
    plain_config,
)
from dofnerf.errors import ConfigError, DataError, DofnerfError
from dofnerf.io import atomic_write_json, atomic_write_text
from dofnerf.runs.record import METRICS_FILE, MetricsRecord


def resolve_run_dir(cfg: DictConfig) -> Path:
    """The run folder: Hydra's output dir in a CLI run, else ``hydra.run.dir`` of a composed config."""
    try:
        output_dir = HydraConfig.get().runtime.output_dir
        if output_dir:
            return Path(output_dir)
    except Exception:  # noqa: BLE001 - composed without a Hydra run
        pass
    if "hydra" in cfg:
        return Path(str(cfg.hydra.run.dir))
    return Path(str(cfg.output_root)) / str(cfg.run_name)


def save_config_copy(cfg: DictConfig, run_dir: Path) -> None:
    """Write ``.hydra/config.yaml`` when the run was not started by Hydra (library / test use), so that
    dofnerf-eval and dofnerf-render can load it."""
    path = run_dir / ".hydra" / "config.yaml"
    if path.is_file():
        return
    plain = plain_config(cfg)
    plain["run_name"] = str(cfg.run_name)
    atomic_write_text(path, OmegaConf.to_yaml(OmegaConf.create(plain)))


def find_resume_checkpoint(cfg: DictConfig, run_dir: Path) -> Optional[str]:
    """The checkpoint to resume from (``resume``): the run folder's last.ckpt when ``true`` and it
    exists, a given checkpoint file, or None (``false``, or nothing to resume)."""
    resume = cfg.resume
    if resume in (False, None, "false"):
        return None
    if resume is True or resume == "true":
        last = run_dir / "checkpoints" / "last.ckpt"
        return str(last) if last.is_file() else None
    path = Path(str(resume))
    if not path.is_file():
        raise ConfigError(f"resume={resume}: checkpoint file not found")
    return str(path)


#: The run folder's record of which configuration it trains (written before the first step).
RUN_CONFIG_FILE = "run_config.json"
#: Where a checkpoint keeps the config hash and config of the run that wrote it (under "dofnerf").
CHECKPOINT_IDENTITY_KEYS = ("config_hash", "config")


def check_checkpoint(path: str, wanted: Optional[dict] = None) -> None:
    """Refuse a corrupt or foreign checkpoint with one clear message; with ``wanted`` (the run's
    ``{"config_hash", "config"}``) also one written by another configuration."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001
        raise DofnerfError(
            f"{path}: checkpoint is corrupt or unreadable ({type(exc).__name__}); delete it or pass resume=false"
        ) from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt or "global_step" not in ckpt:
        raise DofnerfError(f"{path}: not a dofnerf checkpoint (no state_dict / global_step); pass resume=false")
    if wanted is None:
        return
    extra = ckpt.get("dofnerf") or {}
    stored = extra.get("config_hash")
    if stored is None:
        raise DofnerfError(f"{path}: the checkpoint does not say which configuration wrote it (no config hash); "
                           "pass resume=false to train from scratch, or force=true to overwrite the run folder")
    if stored != wanted["config_hash"]:
        diffs = config_differences(extra.get("config") or {}, wanted["config"])
        raise DofnerfError(
            f"{path}: the checkpoint was written by another configuration (config hash {stored}, this run "
            f"{wanted['config_hash']}; keys that differ: {describe_differences(diffs)}); pass resume=false "
            "to train from scratch, or force=true to overwrite the run folder")


def run_identity(cfg: DictConfig) -> dict:
    """``{"config_hash", "config"}``: what a run folder, its checkpoints and metrics.json record."""
    config = hashed_config(cfg)
    return {"config_hash": config_hash(cfg), "config": config}


def stored_identity(run_dir: Path) -> Optional[dict]:
    """The configuration a run folder holds: from run_config.json, else metrics.json (older runs);
    ``{"config_hash", "config" (or None), "source"}``, or None for a folder that holds no run."""
    for name in (RUN_CONFIG_FILE, METRICS_FILE):
        path = run_dir / name
        if not path.is_file():
            continue
        unreadable = f"{path}: unreadable; delete it or pass force=true to overwrite {run_dir}"
        if name == METRICS_FILE:
            try:
                metrics = MetricsRecord.read(path)
            except DataError:
                raise DofnerfError(unreadable) from None
            return {"config_hash": metrics.identity.config_hash, "config": metrics.config, "source": path}
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            raise DofnerfError(unreadable) from None
        return {"config_hash": record.get("config_hash"), "config": record.get("config"), "source": path}
    return None


def default_run_dir(cfg: DictConfig) -> Optional[Path]:
    """Where this configuration's run goes by default: ``output_root`` / the ``run_name`` of
    conf/train.yaml (whatever ``run_name`` or ``hydra.run.dir`` the command line set), or None when
    it cannot be resolved (no Hydra context)."""
    try:
        template = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "train.yaml"), resolve=False)["run_name"]
        copy = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
        OmegaConf.update(copy, "run_name", template, force_add=True)
        return Path(str(copy.output_root)) / str(copy.run_name)
    except Exception:  # noqa: BLE001 - outside a Hydra run the hydra: interpolations cannot resolve
        return None


#: A sweep cell that failed: its error, so that reports can list and rerun it.
FAILED_FILE = "failed.json"
#: Run-folder entries that ``force=true`` removes before training from scratch (Hydra's .hydra stays).
RUN_OUTPUTS = ("checkpoints", "logs", "previews", "renders", METRICS_FILE, FAILED_FILE, RUN_CONFIG_FILE)


def clear_run_outputs(run_dir: Path) -> None:
    """Remove what an earlier run left in ``run_dir`` (:data:`RUN_OUTPUTS`), for ``force=true``."""
    for name in RUN_OUTPUTS:
        path = run_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def claim_run_folder(cfg: DictConfig, run_dir: Path, identity: dict) -> Optional[dict]:
    """Make ``run_dir`` this configuration's folder before any work.

    - a finished run of the same configuration: return its metrics (the caller skips training);
    - a folder that holds another configuration: stop with one message naming the folders and the
      keys that differ, unless ``force=true``;
    - ``force=true``: clear what an earlier run left (:data:`RUN_OUTPUTS`) and train from scratch.

    Otherwise record the configuration in run_config.json and return None (train or resume).
    """
    force = bool(cfg.force)
    stored = stored_identity(run_dir)
    if stored is not None and stored["config_hash"] != identity["config_hash"] and not force:
        own = default_run_dir(cfg)
        where = f"; this configuration's own folder is {own}" if own is not None and own != run_dir else ""
        if stored["config"] is not None:
            keys = describe_differences(config_differences(stored["config"], identity["config"]))
        else:
            keys = "unknown (the folder does not record its config)"
        raise DofnerfError(
            f"{run_dir} holds a run of another configuration (config hash {stored['config_hash']} in "
            f"{stored['source'].name}, this run {identity['config_hash']}; keys that differ: {keys}){where}; "
            f"pass force=true to overwrite {run_dir}")
    if force:
        clear_run_outputs(run_dir)
    elif (run_dir / METRICS_FILE).is_file():
        print(f"{run_dir}: already finished (metrics.json present, same config hash {identity['config_hash']}); "
              "pass force=true to train again")
        return MetricsRecord.read(run_dir).to_dict()
    if not (run_dir / RUN_CONFIG_FILE).is_file():
        atomic_write_json(run_dir / RUN_CONFIG_FILE, identity)
    return None


#: Run-folder entries not copied when a finished run is reused (large and only needed to resume).
REUSE_SKIP = ("checkpoints", ".hydra", FAILED_FILE, RUN_CONFIG_FILE)


def find_finished_twin(cfg: DictConfig, root: Path, run_dir: Path) -> Optional[Path]:
    """A finished run under ``root`` (any depth) whose config hash equals this run's, or None.

    Cells shared by several tables (Table 6's NeRF and "both" rows are cells of Tables 2 and 3 on the
    built-in scenes) are then trained once."""
    if not root.is_dir():
        return None
    wanted = config_hash(cfg)
    own = run_dir.resolve()
    for path in sorted(root.rglob(METRICS_FILE)):
        if path.parent.resolve() == own:
            continue
        try:
            metrics = MetricsRecord.read(path)
        except DataError:
            continue
        if metrics.status == "finished" and metrics.identity.config_hash == wanted:
            return path.parent
    return None


def reuse_finished_run(cfg: DictConfig, run_dir: Path, root: Path) -> Optional[dict]:
    """Copy a finished twin run (same config hash, found under ``root``) into ``run_dir`` instead of
    training; metrics.json is written last (atomically) and records ``reused_from``. None if no twin."""
    twin = find_finished_twin(cfg, root, run_dir)
    if twin is None:
        return None
    run_dir.mkdir(parents=True, exist_ok=True)
    for entry in twin.iterdir():
        if entry.name in REUSE_SKIP or entry.name == METRICS_FILE:
            continue
        target = run_dir / entry.name
        if entry.is_dir():
            shutil.copytree(entry, target, dirs_exist_ok=True)
        else:
            shutil.copy2(entry, target)
    metrics = MetricsRecord.read(twin)
    metrics.identity.run_dir = str(run_dir)
    metrics.reused_from = str(twin)
    save_config_copy(cfg, run_dir)
    if metrics.config is None:
        metrics.config = hashed_config(cfg)
    atomic_write_json(run_dir / RUN_CONFIG_FILE, run_identity(cfg))
    metrics.write(run_dir)
    print(f"{run_dir}: reused the finished run {twin} (same config hash {metrics.identity.config_hash})")
    return metrics.to_dict()


def mark_failed(cfg: DictConfig, message: str) -> Path:
    """Record a failed cell (``failed.json`` in its run folder) so reports can list and rerun it."""
    run_dir = resolve_run_dir(cfg)
    path = run_dir / FAILED_FILE
    atomic_write_json(path, {"status": "failed", "error": message, "config_hash": config_hash(cfg)})
    return path
