"""Callbacks: speed-vs-error curve with previews, wall-clock accounting, atomic checkpoints, progress bar."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, Optional

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import TQDMProgressBar
from lightning.pytorch.plugins.io import TorchCheckpointIO

from dofnerf.io import atomic_path, write_png
from dofnerf.runs.evaluate import evaluate_views


class AtomicCheckpointIO(TorchCheckpointIO):
    """Checkpoints written to a temporary file then renamed: a kill mid-write leaves the old file."""

    def save_checkpoint(self, checkpoint: dict, path: Any, storage_options: Optional[Any] = None) -> None:
        with atomic_path(path) as tmp:
            torch.save(checkpoint, tmp)


#: Smallest disparity range the preview colour map divides by: guards a flat (constant) disparity map.
PREVIEW_MIN_DISPARITY_RANGE = 1e-8


def disparity_to_rgb(disparity: torch.Tensor) -> np.ndarray:
    """(H, W) disparity -> (H, W, 3) colour image in [0, 1] (min-max normalised, 'turbo' colormap)."""
    import matplotlib  # imported on first use: a second of start-up that only previews and renders need

    d = disparity.detach().float().cpu().numpy()
    lo, hi = np.percentile(d, 1), np.percentile(d, 99)
    norm = np.clip((d - lo) / max(hi - lo, PREVIEW_MIN_DISPARITY_RANGE), 0, 1)
    return matplotlib.colormaps["turbo"](norm)[..., :3].astype(np.float32)


def preview_strip(prediction: torch.Tensor, target: torch.Tensor, disparity: torch.Tensor) -> np.ndarray:
    """Side by side: prediction | all-in-focus target | disparity. (H, 3W, 3) float in [0, 1]."""
    return np.concatenate(
        [prediction.clamp(0, 1).numpy(), target.clamp(0, 1).numpy(), disparity_to_rgb(disparity)], axis=1
    )


def untimed_seconds(pl_module) -> float:
    """Seconds of the module's work so far that are not training: the scatter cost probe's paired
    timings (``probe_seconds``, a measurement) and the waits for the turn when runs are interleaved
    (``paused_seconds``, :mod:`dofnerf.train.interleave`)."""
    return float(getattr(pl_module, "probe_seconds", 0.0)) + float(getattr(pl_module, "paused_seconds", 0.0))


class CurveCallback(L.Callback):
    """Every ``every`` steps: PSNR of a fixed subset of test views (all-in-focus) against the training
    wall-clock time, and a preview PNG. Left out of the training time: the evaluations, the scatter cost
    probe (measurement) and the waits of an interleaved benchmark (:func:`untimed_seconds`).

    The curve is kept in ``self.points`` (list of dicts step / wall_seconds / psnr) and saved in
    checkpoints, so a resumed run continues it.
    """

    def __init__(self, every: int, num_views: int, chunk: int, preview_dir: Optional[Path],
                 preview_to_loggers: bool = False) -> None:
        self.every = int(every)
        self.preview_to_loggers = bool(preview_to_loggers)
        self.num_views = int(num_views)
        self.chunk = int(chunk)
        self.preview_dir = Path(preview_dir) if preview_dir else None
        self.points: list[dict] = []
        self.train_seconds = 0.0
        self._last: Optional[float] = None
        self._untimed_seen = 0.0

    def on_train_start(self, trainer, pl_module) -> None:
        self._last = time.perf_counter()
        self._untimed_seen = untimed_seconds(pl_module)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        now = time.perf_counter()
        untimed = untimed_seconds(pl_module)
        if self._last is not None:
            self.train_seconds += max(0.0, now - self._last - (untimed - self._untimed_seen))
        self._untimed_seen = untimed
        step = int(trainer.global_step)
        if self.num_views > 0 and (step % self.every == 0 or step == trainer.max_steps):
            self.evaluate(trainer, pl_module, step)
        self._last = time.perf_counter()

    def evaluate(self, trainer, pl_module, step: int) -> None:
        scene = trainer.datamodule.scene
        ids = scene.test_ids[: self.num_views].tolist()
        if not ids:
            return
        with pl_module.averaged_weights():  # the parameter averages where the run keeps them
            result = evaluate_views(pl_module.backbone, scene, ids, chunk=self.chunk, device=pl_module.device)
        point = {"step": step, "wall_seconds": round(self.train_seconds, 4), "psnr": result["psnr"]}
        if self.points and self.points[-1]["step"] == step:
            self.points[-1] = point
        else:
            self.points.append(point)
        pl_module.last_test_psnr = result["psnr"]
        for logger in trainer.loggers:
            logger.log_metrics({"curve/test_psnr": result["psnr"], "curve/wall_seconds": self.train_seconds}, step=step)
        if self.preview_dir is not None or self.preview_to_loggers:
            index = ids[0]
            image = result["images"][index]
            strip = preview_strip(image["rgb"], scene.images[index].float(), image["disparity"])
            if self.preview_dir is not None:
                write_png(self.preview_dir / f"step{step:07d}.png", strip)
            if self.preview_to_loggers:
                log_preview(trainer.loggers, strip, step, f"preview/view_{index:03d}")

    def state_dict(self) -> dict:
        return {"points": self.points, "train_seconds": self.train_seconds}

    def load_state_dict(self, state_dict: dict) -> None:
        self.points = list(state_dict.get("points", []))
        self.train_seconds = float(state_dict.get("train_seconds", 0.0))


def log_preview(loggers, strip: np.ndarray, step: int, tag: str) -> int:
    """Send an (H, W, 3) preview image to the loggers that take images (TensorBoard, W&B); returns
    how many took it."""
    taken = 0
    for logger in loggers:
        experiment = getattr(logger, "experiment", None)
        if type(logger).__name__ == "TensorBoardLogger" and hasattr(experiment, "add_image"):
            experiment.add_image(tag, strip, global_step=step, dataformats="HWC")
            taken += 1
        elif hasattr(logger, "log_image"):
            logger.log_image(key=tag, images=[strip], step=step)
            taken += 1
    return taken


class PhaseProgressBar(TQDMProgressBar):
    """Progress bar that shows the phase (pretrain | joint) next to loss and PSNR."""

    def get_metrics(self, trainer, pl_module) -> dict:
        items = super().get_metrics(trainer, pl_module)
        items.pop("v_num", None)
        if hasattr(pl_module, "phase"):
            items["phase"] = pl_module.phase()
        if getattr(pl_module, "last_test_psnr", None) is not None:
            items["test_psnr"] = f"{pl_module.last_test_psnr:.2f}"
        return items


def _clock(seconds: float) -> str:
    minutes, secs = divmod(int(round(max(seconds, 0.0))), 60)
    return f"{minutes}:{secs:02d}"


class PlainProgressLog(L.Callback):
    """Progress for logs (stdout not a terminal: sweeps, CI, ``> file``): one plain line every
    ``every`` steps and at the end, instead of a carriage-return bar that floods the file.

    Line: ``step 300/3000 (10%) phase=pretrain loss=0.0123 train_psnr=19.1 test_psnr=18.3 elapsed 0:17 eta 2:34``.
    """

    def __init__(self, total_steps: int, lines: int = 20, stream=None) -> None:
        self.total = int(total_steps)
        self.every = max(1, self.total // max(1, int(lines)))
        self.stream = stream
        self._started: Optional[float] = None
        self._first_step = 0

    def on_train_start(self, trainer, pl_module) -> None:
        self._started = time.perf_counter()
        self._first_step = int(trainer.global_step)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = int(trainer.global_step)
        if step % self.every and step < self.total:
            return
        elapsed = time.perf_counter() - (self._started or time.perf_counter())
        done = max(step - self._first_step, 1)
        eta = elapsed / done * (self.total - step)
        metrics = trainer.callback_metrics
        parts = [f"step {step}/{self.total} ({100 * step // max(self.total, 1)}%)"]
        if hasattr(pl_module, "phase"):
            parts.append(f"phase={pl_module.phase()}")
        for name, fmt in (("loss", "{:.4g}"), ("train_psnr", "{:.2f}")):
            if name in metrics:
                parts.append(f"{name}={fmt.format(float(metrics[name]))}")
        if getattr(pl_module, "last_test_psnr", None) is not None:
            parts.append(f"test_psnr={pl_module.last_test_psnr:.2f}")
        parts.append(f"elapsed {_clock(elapsed)} eta {_clock(eta)}")
        print(" ".join(parts), file=self.stream or sys.stdout, flush=True)


class StopAtStep(L.Callback):
    """Stop training after global step ``step`` (``train.stop_at_step``: split a run over several launches)."""

    def __init__(self, step: int) -> None:
        self.step = int(step)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if trainer.global_step >= self.step:
            trainer.should_stop = True
