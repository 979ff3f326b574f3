"""The plain progress log used when stdout is not a terminal (sweeps, CI logs)."""

from __future__ import annotations

import io
from types import SimpleNamespace

import torch

from dofnerf.train.callbacks import PlainProgressLog


def test_plain_progress_log_prints_a_bounded_number_of_lines():
    stream = io.StringIO()
    log = PlainProgressLog(total_steps=1000, lines=10, stream=stream)
    trainer = SimpleNamespace(global_step=0, callback_metrics={"loss": torch.tensor(0.25), "train_psnr": torch.tensor(6.0)})
    module = SimpleNamespace(phase=lambda: "pretrain", last_test_psnr=None)
    log.on_train_start(trainer, module)
    for step in range(1, 1001):
        trainer.global_step = step
        log.on_train_batch_end(trainer, module, None, None, step)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10, lines
    assert "\r" not in stream.getvalue()
    assert lines[-1].startswith("step 1000/1000 (100%) phase=pretrain loss=0.25 train_psnr=6.00")
    assert "eta 0:00" in lines[-1]


def test_plain_progress_log_always_prints_the_last_step():
    stream = io.StringIO()
    log = PlainProgressLog(total_steps=7, lines=2, stream=stream)
    trainer = SimpleNamespace(global_step=0, callback_metrics={})
    module = SimpleNamespace(last_test_psnr=17.5)
    log.on_train_start(trainer, module)
    for step in range(1, 8):
        trainer.global_step = step
        log.on_train_batch_end(trainer, module, None, None, step)
    lines = stream.getvalue().splitlines()
    assert lines[-1].startswith("step 7/7 (100%) test_psnr=17.50")
    assert len(lines) == 3  # steps 3, 6 and the last
