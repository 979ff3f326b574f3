"""Lightning wiring: the Trainer with dofnerf's callbacks, loggers and atomic checkpoints."""

from __future__ import annotations

import importlib.util
import logging
import sys
import warnings
from pathlib import Path
from typing import Sequence

import lightning as L
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger
from omegaconf import DictConfig, OmegaConf

from dofnerf.errors import ConfigError
from dofnerf.train.callbacks import AtomicCheckpointIO, CurveCallback, PhaseProgressBar, PlainProgressLog, StopAtStep

#: Lightning's notices that do not apply to step-sampled manual-optimisation training (real warnings stay).
QUIET_WARNINGS = (
    ".*val_dataloader.*validation_step.*",
    ".*ModelCheckpoint with manual optimization.*",
    ".*LeafSpec.*",
    ".*does not have many workers.*",
    ".*IterableDataset.*__len__.*",
    ".*GPU available but not used.*",
)
#: Progress-bar refreshes over a run on a terminal.
PROGRESS_BAR_UPDATES = 200


def quiet_lightning() -> None:
    """Keep the console to the progress bar and our own lines (Lightning's tips and the notices that
    do not apply to step-sampled training are silenced; real warnings stay)."""
    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        logging.getLogger(name).setLevel(logging.WARNING)
    for pattern in QUIET_WARNINGS:
        warnings.filterwarnings("ignore", message=pattern)


def curve_callback(cfg: DictConfig, run_dir: Path) -> CurveCallback:
    """The speed-vs-error curve with previews (``eval.curve_every``, ``eval.curve_views``)."""
    return CurveCallback(
        every=int(cfg.eval.curve_every),
        num_views=int(cfg.eval.curve_views),
        chunk=int(cfg.eval.chunk_rays),
        preview_dir=run_dir / "previews",
        preview_to_loggers=bool(cfg.logger.preview_images),
    )


def build_loggers(cfg: DictConfig, run_dir: Path) -> list:
    """The loggers of the ``logger`` config group (default: CSV and TensorBoard); ConfigError when W&B
    is selected but not installed."""
    chosen = cfg.logger  # typed (LoggerConfig): every key has its one default there
    loggers = []
    if chosen.csv:
        # one CSV folder per launch (a resumed run must not overwrite the log of the launch before it)
        loggers.append(CSVLogger(str(run_dir), name="logs", version=f"csv-{len(list((run_dir / 'logs').glob('csv-*')))}"))
    if chosen.tensorboard:
        loggers.append(TensorBoardLogger(str(run_dir), name="logs", version="tb", default_hp_metric=False))
    if chosen.wandb:
        if importlib.util.find_spec("wandb") is None:
            raise ConfigError("logger=wandb: the wandb package is not installed; pip install wandb "
                              "(or choose logger=tensorboard / logger=csv)")
        from lightning.pytorch.loggers import WandbLogger

        loggers.append(WandbLogger(project=str(chosen.wandb_project), save_dir=str(run_dir),
                                   name=str(run_dir.name)))
    return loggers


def build_trainer(cfg: DictConfig, run_dir: Path, curve: CurveCallback,
                  extra_callbacks: Sequence[L.Callback] = ()) -> L.Trainer:
    """A Trainer for ``train.steps`` steps into ``run_dir``: checkpoints every ``checkpoint.every_steps``
    (atomic, ``last.ckpt`` kept), CSV and TensorBoard logs, the curve, and a progress bar on a terminal
    or plain progress lines otherwise; ``trainer.*`` are Lightning's own arguments. ``extra_callbacks``
    run after dofnerf's own (an interleaved benchmark's turn passing: train/interleave.py)."""
    train = cfg.train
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
    callbacks: list[L.Callback] = [curve, checkpoint]
    if train.stop_at_step is not None:
        callbacks.append(StopAtStep(int(train.stop_at_step)))
    if enable_bar and sys.stdout.isatty():
        callbacks.append(PhaseProgressBar(refresh_rate=max(1, int(train.steps) // PROGRESS_BAR_UPDATES)))
    elif enable_bar:  # a log file or a pipe: plain lines, not a carriage-return bar
        callbacks.append(PlainProgressLog(int(train.steps)))
        enable_bar = False
    callbacks.extend(extra_callbacks)
    return L.Trainer(
        max_steps=int(train.steps),
        default_root_dir=str(run_dir),
        callbacks=callbacks,
        logger=build_loggers(cfg, run_dir),
        plugins=[AtomicCheckpointIO()],
        enable_progress_bar=enable_bar,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        limit_val_batches=0,
        precision=str(train.precision),
        **trainer_kwargs,
    )
