"""One training run from a composed config: claim the run folder, train (or resume), evaluate
all-in-focus, write metrics.json.

Used by ``dofnerf-train`` (and by sweeps, one call per cell). The run folder's layout and lifecycle are
:mod:`dofnerf.runs.folder`'s; metrics.json is :class:`dofnerf.runs.record.MetricsRecord`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional, Sequence

import lightning as L
import torch
from omegaconf import DictConfig

from dofnerf.config import config_hash, group_choice, hashed_config, module_config, validate_train_config
from dofnerf.data.datamodule import DofDataModule
from dofnerf.data.from_config import load_scene_from_config
from dofnerf.data.scene import scene_info_for
from dofnerf.errors import ConfigError, DofnerfError
from dofnerf.io import write_png
from dofnerf.ops.scatter import resolve_backend
from dofnerf.runs.evaluate import evaluate_stats, evaluate_views, lens_report, score_summary
from dofnerf.runs.folder import (
    FAILED_FILE,
    check_checkpoint,
    claim_run_folder,
    find_resume_checkpoint,
    resolve_run_dir,
    reuse_finished_run,
    run_identity,
    save_config_copy,
)
from dofnerf.runs.load import lens_focus_set_of_image, lens_group_of_image
from dofnerf.runs.machine import device_name, git_commit, peak_memory_mb, set_threads
from dofnerf.runs.record import MetricsRecord, RunIdentity
from dofnerf.runs.refocus import reference_block, refocus_gamma
from dofnerf.runs.scores import LpipsScorer
from dofnerf.train.fit import build_trainer, curve_callback, quiet_lightning
from dofnerf.train.module import DofNerfModule
from dofnerf.train.timing import timing_report


def train_run(cfg: DictConfig, run_dir: Optional[Path] = None, *,
              extra_callbacks: Sequence[L.Callback] = ()) -> dict:
    """Train (or resume), evaluate and write metrics.json; return its content (a finished run's
    metrics, or ``{"status": "stopped", "steps": N}`` after ``train.stop_at_step``).

    ``run_dir``: the run folder (default: Hydra's output folder, see :func:`resolve_run_dir`).
    ``extra_callbacks``: added to the trainer's (an interleaved benchmark: :mod:`dofnerf.train.interleave`)."""
    validate_train_config(cfg)
    set_threads(cfg.threads)
    quiet_lightning()
    run_dir = resolve_run_dir(cfg) if run_dir is None else Path(run_dir)
    identity = run_identity(cfg)
    finished = claim_run_folder(cfg, run_dir, identity)
    if finished is not None:
        return finished
    if cfg.reuse_from and not cfg.force and not (run_dir / "checkpoints" / "last.ckpt").is_file():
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
        sparse_batch_rays=int(train.sparse_batch_rays),
    )
    datamodule.setup()
    module_cfg = module_config(cfg)
    module = DofNerfModule(module_cfg, scene_info_for(scene), scene.num_images, identity=identity,
                           lens_group_of_image=lens_group_of_image(module_cfg, scene),
                           lens_focus_set_of_image=lens_focus_set_of_image(module_cfg, scene))

    ckpt_path = find_resume_checkpoint(cfg, run_dir)
    if ckpt_path is not None:
        check_checkpoint(ckpt_path, identity)
        print(f"resuming from {ckpt_path}")
    curve = curve_callback(cfg, run_dir)
    trainer = build_trainer(cfg, run_dir, curve, extra_callbacks)
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
    if module.global_step < int(train.steps):
        if train.stop_at_step is not None:
            trainer.save_checkpoint(str(run_dir / "checkpoints" / "last.ckpt"))
            print(f"stopped at step {module.global_step} (train.stop_at_step); rerun to resume")
            return {"status": "stopped", "steps": int(module.global_step)}
        raise DofnerfError(f"training stopped at step {module.global_step} of {train.steps}")
    module.apply_averaged_weights()  # train.ema_decay: the final model is the average
    return finish_run(cfg, module, scene, run_dir, curve=curve.points, wall_seconds=time.perf_counter() - started,
                      train_seconds=curve.train_seconds)


def run_identity_record(cfg: DictConfig, run_dir: Path) -> RunIdentity:
    """metrics.json's ``identity`` of a run of ``cfg`` in ``run_dir``."""
    dof = bool(cfg.method.dof)
    return RunIdentity(
        dataset=str(cfg.data.kind) if cfg.data.kind != "builtin" else "builtin",
        data_config=group_choice(cfg, "data"),
        scene=str(cfg.data.scene),
        train_mix=str(cfg.data.train_mix),
        backbone=group_choice(cfg, "backbone"),
        method=str(cfg.method.name),
        lens_row=group_choice(cfg, "lens") if dof else None,
        learn_aperture=bool(cfg.lens.learn_aperture) if dof else None,
        learn_focus=bool(cfg.lens.learn_focus) if dof else None,
        profile=group_choice(cfg, "profile"),
        experiment=group_choice(cfg, "experiment", default="null"),
        seed=int(cfg.seed),
        git_commit=git_commit(),
        config_hash=config_hash(cfg),
        run_dir=str(run_dir),
    )


def finish_run(cfg: DictConfig, module: DofNerfModule, scene, run_dir: Path, *, curve: list, wall_seconds: float,
               train_seconds: float) -> dict:
    """Evaluate test views all-in-focus, write renders and metrics.json (atomically, last); return its content."""
    device = module.device
    lpips = LpipsScorer(str(cfg.eval.lpips_net), device=device)
    result = evaluate_views(
        module.backbone, scene, scene.test_ids.tolist(), chunk=int(cfg.eval.chunk_rays), lpips=lpips, device=device
    )
    images = result.pop("images")
    for index, image in images.items():
        write_png(run_dir / "renders" / f"test_{index:03d}.png", image["rgb"].numpy())
    stats_probe = evaluate_stats(module, scene)
    reference = reference_block(scene, images, gamma=refocus_gamma(cfg), lpips=lpips)
    record = MetricsRecord(
        status="finished",
        identity=run_identity_record(cfg, run_dir),
        config=hashed_config(cfg),
        metrics=score_summary(result, str(cfg.eval.lpips_net), lpips),
        views=result["views"],
        steps=int(module.global_step),
        wall_seconds=wall_seconds,
        train_seconds=train_seconds,
        lens_search_seconds=module.lens_search_seconds,
        probe_seconds=module.probe_seconds if module.use_dof else None,
        timing_ms=timing_report(module.timings),
        render_seconds_per_image=result["render_seconds_per_image"],
        field_evals_per_ray=stats_probe.get("field_evals_per_ray"),
        peak_memory_mb=peak_memory_mb(device),
        device=device_name(device),
        threads=torch.get_num_threads(),
        scatter_backend=resolve_backend(None, torch.device(device), 3) if module.use_dof else None,
        curve=curve,
        lens=lens_report(module, scene),
        reference=reference,
    )
    record.write(run_dir)
    return record.to_dict()
