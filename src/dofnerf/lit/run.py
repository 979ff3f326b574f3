"""One training run from a composed config: train, evaluate all-in-focus, write metrics.json.

Used by ``dofnerf-train`` (and by sweeps, one call per cell). The run folder holds::

    .hydra/                 the composed config (Hydra)
    checkpoints/last.ckpt   resumable checkpoint (written atomically every checkpoint.every_steps)
    logs/                   CSV and TensorBoard logs
    previews/stepNNNNNNN.png  prediction | all-in-focus | disparity at each curve point
    renders/test_NNN.png    final all-in-focus renders of the test views
    metrics.json            written last, atomically: its presence means the run finished
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Optional

import torch
from omegaconf import DictConfig, OmegaConf

from dofnerf.api import SceneInfo
from dofnerf.config import (
    config_differences,
    config_hash,
    describe_differences,
    group_choice,
    hashed_config,
    plain_config,
    validate_train_config,
)
from dofnerf.dof.recovery import image_recovery, recovery_summary
from dofnerf.errors import ConfigError, DofnerfError
from dofnerf.io import atomic_write_json, write_png

METRICS_FILE = "metrics.json"
SCHEMA_VERSION = 1


def scene_info_for(scene) -> SceneInfo:
    """The SceneInfo a backbone is built with."""
    if scene.ndc:
        near, far = 0.0, 1.0
        bbox = ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    else:
        near, far = float(scene.near), float(scene.far)
        centres = scene.poses[:, :, 3]
        lo = (centres.min(0).values - far).tolist()
        hi = (centres.max(0).values + far).tolist()
        bbox = (tuple(lo), tuple(hi))
    return SceneInfo(
        ndc=bool(scene.ndc), near=near, far=far, ndc_near=float(scene.ndc_near), scene_bbox=bbox,
        num_images=scene.num_images,
    )


def git_commit() -> Optional[str]:
    """The commit of the dofnerf source tree, or None outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _peak_memory_mb(device: torch.device) -> float:
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _median(values: list[float]) -> Optional[float]:
    if not values:
        return None
    return float(torch.tensor(values, dtype=torch.float64).median())


def quiet_lightning() -> None:
    """Keep the console to the progress bar and our own lines (Lightning's tips and the notices that
    do not apply to step-sampled training are silenced; real warnings stay)."""
    import logging
    import warnings

    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        logging.getLogger(name).setLevel(logging.WARNING)
    for pattern in (
        ".*val_dataloader.*validation_step.*",
        ".*ModelCheckpoint with manual optimization.*",
        ".*LeafSpec.*",
        ".*does not have many workers.*",
        ".*IterableDataset.*__len__.*",
        ".*GPU available but not used.*",
    ):
        warnings.filterwarnings("ignore", message=pattern)


def set_threads(cfg: DictConfig) -> None:
    threads = cfg.get("threads")
    if threads is None:
        threads = max(1, min(os.cpu_count() or 1, 8))
    torch.set_num_threads(int(threads))


def resolve_run_dir(cfg: DictConfig) -> Path:
    """The run folder: Hydra's output dir in a CLI run, else ``hydra.run.dir`` of a composed config."""
    try:
        from hydra.core.hydra_config import HydraConfig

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
    from dofnerf.io import atomic_write_text

    plain = plain_config(cfg)
    plain["run_name"] = str(cfg.run_name)
    atomic_write_text(path, OmegaConf.to_yaml(OmegaConf.create(plain)))


def lens_group_of_image(cfg, scene) -> Optional[list[int]]:
    """The lens group of every image of ``scene`` under ``lens.groups`` (runs saved before the key
    existed used one K per image)."""
    from dofnerf.dof.estimate import lens_groups

    if not cfg.method.dof:
        return None
    mode = str(cfg.lens.get("groups", "image"))
    return lens_groups(scene.kinds, mode)[0]


def find_resume_checkpoint(cfg: DictConfig, run_dir: Path) -> Optional[str]:
    resume = cfg.get("resume", True)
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
    import json

    for name in (RUN_CONFIG_FILE, METRICS_FILE):
        path = run_dir / name
        if not path.is_file():
            continue
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            raise DofnerfError(f"{path}: unreadable; delete it or pass force=true to overwrite {run_dir}") from None
        if name == METRICS_FILE:
            record = {**(record.get("identity") or {}), "config": record.get("config")}
        return {"config_hash": record.get("config_hash"), "config": record.get("config"), "source": path}
    return None


def default_run_dir(cfg: DictConfig) -> Optional[Path]:
    """Where this configuration's run goes by default: ``output_root`` / the ``run_name`` of
    conf/train.yaml (whatever ``run_name`` or ``hydra.run.dir`` the command line set), or None when
    it cannot be resolved (no Hydra context)."""
    from dofnerf.config import CONF_DIR

    try:
        template = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "train.yaml"), resolve=False)["run_name"]
        copy = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
        OmegaConf.update(copy, "run_name", template, force_add=True)
        return Path(str(copy.output_root)) / str(copy.run_name)
    except Exception:  # noqa: BLE001 - outside a Hydra run the hydra: interpolations cannot resolve
        return None


#: Run-folder entries that ``force=true`` removes before training from scratch (Hydra's .hydra stays).
RUN_OUTPUTS = ("checkpoints", "logs", "previews", "renders", "metrics.json", "failed.json", RUN_CONFIG_FILE)


def clear_run_outputs(run_dir: Path) -> None:
    """Remove what an earlier run left in ``run_dir`` (:data:`RUN_OUTPUTS`), for ``force=true``."""
    import shutil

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
    import json

    force = bool(cfg.get("force", False))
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
        return json.loads((run_dir / METRICS_FILE).read_text())
    if not (run_dir / RUN_CONFIG_FILE).is_file():
        atomic_write_json(run_dir / RUN_CONFIG_FILE, identity)
    return None


def train_run(cfg: DictConfig, run_dir: Optional[Path] = None) -> dict:
    """Train (or resume), evaluate and write metrics.json; return the metrics dict.

    ``run_dir``: the run folder (default: Hydra's output folder, see :func:`resolve_run_dir`)."""
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

    from dofnerf.data.datamodule import DofDataModule
    from dofnerf.data.from_config import load_scene_from_config
    from dofnerf.lit.callbacks import (
        AtomicCheckpointIO,
        CurveCallback,
        PhaseProgressBar,
        PlainProgressLog,
        StopAtStep,
    )
    from dofnerf.lit.module import DofNerfModule

    validate_train_config(cfg)
    set_threads(cfg)
    quiet_lightning()
    run_dir = resolve_run_dir(cfg) if run_dir is None else Path(run_dir)
    identity = run_identity(cfg)
    finished = claim_run_folder(cfg, run_dir, identity)
    if finished is not None:
        return finished
    if cfg.get("reuse_from") and not cfg.get("force", False) and not (run_dir / "checkpoints" / "last.ckpt").is_file():
        reused = reuse_finished_run(cfg, run_dir, Path(str(cfg.reuse_from)))
        if reused is not None:
            return reused
    save_config_copy(cfg, run_dir)
    if (run_dir / FAILED_FILE).is_file():
        (run_dir / FAILED_FILE).unlink()  # a new attempt; written again if it fails again
    started = time.perf_counter()
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)

    scene = load_scene_from_config(cfg.data)
    train = cfg.train
    if int(train.patch_size) > min(scene.height, scene.width):
        raise ConfigError(
            f"train.patch_size={train.patch_size} is larger than the images ({scene.width}x{scene.height})"
        )
    datamodule = DofDataModule(
        scene,
        batch_rays=int(train.batch_rays),
        patch_size=int(train.patch_size),
        anchor_stride=int(train.anchor_stride),
        anchor_mode=str(train.anchor_mode),
        seed=int(cfg.seed),
        num_pretrain_steps=int(train.pretrain_steps),
        sparse_batch_rays=int(train.get("sparse_batch_rays", 512)),
    )
    datamodule.setup()
    plain = plain_config(cfg)
    module = DofNerfModule(plain, scene_info_for(scene), scene.num_images, identity=identity,
                           lens_group_of_image=lens_group_of_image(cfg, scene))

    ckpt_path = find_resume_checkpoint(cfg, run_dir)
    if ckpt_path is not None:
        check_checkpoint(ckpt_path, identity)
        print(f"resuming from {ckpt_path}")
    curve = CurveCallback(
        every=int(cfg.eval.curve_every),
        num_views=int(cfg.eval.curve_views),
        chunk=int(cfg.eval.chunk_rays),
        preview_dir=run_dir / "previews",
    )
    checkpoint = ModelCheckpoint(
        dirpath=str(run_dir / "checkpoints"),
        filename="step{step:07d}",
        every_n_train_steps=int(cfg.checkpoint.every_steps),
        save_last=True,
        save_top_k=1,
        monitor="step",
        mode="max",
        auto_insert_metric_name=False,
    )
    trainer_kwargs = OmegaConf.to_container(cfg.trainer, resolve=True)
    enable_bar = bool(trainer_kwargs.pop("enable_progress_bar", True))
    callbacks = [curve, checkpoint]
    if train.get("stop_at_step") is not None:
        callbacks.append(StopAtStep(int(train.stop_at_step)))
    if enable_bar and sys.stdout.isatty():
        callbacks.append(PhaseProgressBar(refresh_rate=max(1, int(train.steps) // 200)))
    elif enable_bar:  # a log file or a pipe: plain lines, not a carriage-return bar
        callbacks.append(PlainProgressLog(int(train.steps)))
        enable_bar = False
    trainer = L.Trainer(
        max_steps=int(train.steps),
        default_root_dir=str(run_dir),
        callbacks=callbacks,
        logger=[
            # one CSV folder per session (a resumed run must not overwrite the earlier session's log)
            CSVLogger(str(run_dir), name="logs", version=f"csv-{len(list((run_dir / 'logs').glob('csv-*')))}"),
            TensorBoardLogger(str(run_dir), name="logs", version="tb", default_hp_metric=False),
        ],
        plugins=[AtomicCheckpointIO()],
        enable_progress_bar=enable_bar,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        limit_val_batches=0,
        precision=str(train.precision),
        **trainer_kwargs,
    )
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
    if module.global_step < int(train.steps):
        if train.get("stop_at_step") is not None:
            trainer.save_checkpoint(str(run_dir / "checkpoints" / "last.ckpt"))
            print(f"stopped at step {module.global_step} (train.stop_at_step); rerun to resume")
            return {"status": "stopped", "steps": int(module.global_step)}
        raise DofnerfError(f"training stopped at step {module.global_step} of {train.steps}")
    module.apply_averaged_weights()  # train.ema_decay: the final model is the average
    return finish_run(cfg, module, scene, run_dir, curve=curve.points, wall_seconds=time.perf_counter() - started,
                      train_seconds=curve.train_seconds)


FAILED_FILE = "failed.json"
#: Run-folder entries not copied when a finished run is reused (large and only needed to resume).
REUSE_SKIP = ("checkpoints", ".hydra", FAILED_FILE, RUN_CONFIG_FILE)


def find_finished_twin(cfg: DictConfig, root: Path, run_dir: Path) -> Optional[Path]:
    """A finished run under ``root`` (any depth) whose config hash equals this run's, or None.

    Cells shared by several tables (Table 6's NeRF and "both" rows are cells of Tables 2 and 3 on the
    built-in scenes) are then trained once."""
    import json

    if not root.is_dir():
        return None
    wanted = config_hash(cfg)
    own = run_dir.resolve()
    for path in sorted(root.rglob(METRICS_FILE)):
        if path.parent.resolve() == own:
            continue
        try:
            metrics = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        identity = metrics.get("identity") or {}
        if metrics.get("status") == "finished" and identity.get("config_hash") == wanted:
            return path.parent
    return None


def reuse_finished_run(cfg: DictConfig, run_dir: Path, root: Path) -> Optional[dict]:
    """Copy a finished twin run (same config hash, found under ``root``) into ``run_dir`` instead of
    training; metrics.json is written last (atomically) and records ``reused_from``. None if no twin."""
    import json
    import shutil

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
    metrics = json.loads((twin / METRICS_FILE).read_text())
    metrics["identity"]["run_dir"] = str(run_dir)
    metrics["reused_from"] = str(twin)
    save_config_copy(cfg, run_dir)
    metrics.setdefault("config", hashed_config(cfg))
    atomic_write_json(run_dir / RUN_CONFIG_FILE, run_identity(cfg))
    atomic_write_json(run_dir / METRICS_FILE, metrics)
    print(f"{run_dir}: reused the finished run {twin} (same config hash {metrics['identity']['config_hash']})")
    return metrics


def mark_failed(cfg: DictConfig, message: str) -> Path:
    """Record a failed cell (``failed.json`` in its run folder) so reports can list and rerun it."""
    run_dir = resolve_run_dir(cfg)
    path = run_dir / FAILED_FILE
    atomic_write_json(path, {"status": "failed", "error": message, "config_hash": config_hash(cfg)})
    return path


def lens_report(module, scene) -> Optional[dict]:
    """Learned K and focus per training image in dataset units, with errors against ground truth."""
    if module.lens is None:
        return None

    K = module.lens.K().detach().cpu()
    focus = module.lens.focus_disparity().detach().cpu()
    scale = float(scene.scale)
    truth = scene.lens_truth
    units = module.cfg["method"]["units"]
    rows = []
    for index in scene.train_ids.tolist():
        row: dict[str, Any] = {
            "index": int(index),
            "kind": scene.kinds[index],
            "K": float(K[index]) / scale if units == "physical" else float(K[index]),
            "focus_disparity": float(focus[index]) * scale if units == "physical" else float(focus[index]),
            "units": "dataset" if units == "physical" else "legacy",
        }
        row["focus_distance"] = 1.0 / row["focus_disparity"] if row["focus_disparity"] > 0 else None
        if module.lens_init_report and int(index) in module.lens_init_report:
            row["group"] = module.lens_init_report[int(index)].get("group")
            row["init_in_focus"] = module.lens_init_report[int(index)].get("in_focus")
        if truth is not None and units == "physical":
            t = truth[index]
            row["K_true"] = t.K_px_per_disparity
            row["focus_disparity_true"] = t.focus_disparity
            row.update(image_recovery(K=row["K"], focus_disparity=row["focus_disparity"], K_true=t.K_px_per_disparity,
                                      focus_disparity_true=t.focus_disparity,
                                      disparity_range=_true_disparity_range(scene, index)))
        rows.append(row)
    summary: dict[str, Any] = recovery_summary(rows) if truth is not None and units == "physical" else {}
    fg = [r["focus_disparity"] for r in rows if r["kind"] == "f4_obj"]
    bg = [r["focus_disparity"] for r in rows if r["kind"] == "f4_bak"]
    # foreground-focused images focus nearer: larger focus disparity than every background-focused one
    summary["focus_order_ok"] = (min(fg) > max(bg)) if fg and bg else None
    summary["scatter_steps"] = module.scatter_ran
    summary["scatter_skipped_in_focus"] = module.scatter_skipped
    summary["in_focus_ray_steps"] = module.in_focus_ray_steps
    return {"per_image": rows, "summary": summary, "init": module.lens_init_report}


def _true_disparity_range(scene, index: int) -> Optional[tuple[float, float]]:
    """(1/z_max, 1/z_min) of image ``index``'s true depth map in dataset units, or None without one."""
    depth = (scene.extras or {}).get("depth")
    if depth is None:
        return None
    z = depth[index].double() / float(scene.scale)  # working -> dataset units
    z = z[torch.isfinite(z) & (z > 0)]
    if z.numel() == 0:
        return None
    return float(1.0 / z.max()), float(1.0 / z.min())


def timing_report(module) -> dict:
    t = module.timings
    out = {name: _median(values) for name, values in sorted(t.items())}
    with_s, without_s = _median(t.get("probe_with_scatter_ms", [])), _median(t.get("probe_without_scatter_ms", []))
    out["scatter_overhead_ratio"] = (with_s / without_s) if with_s and without_s else None
    return out


def score_summary(result: dict, lpips_net: str, lpips) -> dict:
    """The ``metrics`` block of metrics.json from :func:`evaluate_views`' result (train and eval share it)."""
    return {
        "psnr": result["psnr"],
        "ssim": result["ssim"],
        "lpips": result["lpips"],
        "lpips_net": lpips_net,
        "lpips_note": lpips.unavailable_reason,
    }


def finish_run(cfg, module, scene, run_dir: Path, *, curve, wall_seconds: float, train_seconds: float) -> dict:
    """Evaluate test views all-in-focus, write renders and metrics.json (atomically, last)."""
    from dofnerf.lit.evaluate import evaluate_views
    from dofnerf.lit.metrics import LpipsScorer

    device = module.device
    lpips = LpipsScorer(str(cfg.eval.lpips_net), device=device)
    result = evaluate_views(
        module.backbone, scene, scene.test_ids.tolist(), chunk=int(cfg.eval.chunk_rays), lpips=lpips, device=device
    )
    for index, image in result.pop("images").items():
        write_png(run_dir / "renders" / f"test_{index:03d}.png", image["rgb"].numpy())
    stats_probe = evaluate_stats(module, scene)
    metrics = {
        "schema": SCHEMA_VERSION,
        "status": "finished",
        "identity": {
            "dataset": str(cfg.data.kind) if cfg.data.kind != "builtin" else "builtin",
            "data_config": group_choice(cfg, "data"),
            "scene": str(cfg.data.scene),
            "train_mix": str(cfg.data.train_mix),
            "backbone": group_choice(cfg, "backbone"),
            "method": str(cfg.method.name),
            "lens_row": group_choice(cfg, "lens") if cfg.method.dof else None,
            "learn_aperture": bool(cfg.lens.learn_aperture) if cfg.method.dof else None,
            "learn_focus": bool(cfg.lens.learn_focus) if cfg.method.dof else None,
            "profile": group_choice(cfg, "profile"),
            "experiment": group_choice(cfg, "experiment", default="null"),
            "seed": int(cfg.seed),
            "git_commit": git_commit(),
            "config_hash": config_hash(cfg),
            "run_dir": str(run_dir),
        },
        "config": hashed_config(cfg),
        "metrics": score_summary(result, str(cfg.eval.lpips_net), lpips),
        "views": result["views"],
        "steps": int(module.global_step),
        "wall_seconds": wall_seconds,
        "train_seconds": train_seconds,
        "timing_ms": timing_report(module),
        "render_seconds_per_image": result["render_seconds_per_image"],
        "field_evals_per_ray": stats_probe.get("field_evals_per_ray"),
        "peak_memory_mb": _peak_memory_mb(device),
        "device": _device_name(device),
        "threads": torch.get_num_threads(),
        "curve": curve,
        "lens": lens_report(module, scene),
    }
    atomic_write_json(run_dir / METRICS_FILE, metrics)
    return metrics


def evaluate_stats(module, scene) -> dict:
    """Backbone stats (e.g. field evaluations per ray) over one test view's rays, evaluation mode."""
    from dofnerf.data.rays import image_rays

    index = int(scene.test_ids[0]) if len(scene.test_ids) else 0
    rays = image_rays(scene, index).to(module.device)
    with torch.no_grad():
        module.backbone.eval()
        out = module.backbone.render_rays_chunked(rays, chunk=8192)
    return dict(out.stats)


def _device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    import platform

    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"cpu ({model}, {torch.get_num_threads()} threads)"
