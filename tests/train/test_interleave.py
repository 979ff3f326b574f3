"""Interleaved training runs (dofnerf.train.interleave): strict round-robin turns in one thread, finished
or failed runs leaving the rotation, the gradient mode kept per run, and the waits kept out of a run's
training time."""

from __future__ import annotations

import threading
import time

import pytest
import torch

from dofnerf.train.callbacks import CurveCallback, untimed_seconds
from dofnerf.train.interleave import InterleavedSteps, run_interleaved, yield_turn


class _Module:
    probe_seconds = 0.0


def _stepper(log: list, name: str, steps: int, seconds: float = 0.002):
    """A job that 'trains' ``steps`` steps: each records its name and thread and passes the turn through
    the callback, as a trainer does after every step."""

    def job(callbacks):
        (callback,) = callbacks
        module = _Module()
        for step in range(steps):
            log.append((name, step, threading.get_ident()))
            time.sleep(seconds)
            callback.on_train_batch_end(None, module, None, None, step)
        return {"steps": steps, "paused": module.paused_seconds}

    return job


def test_jobs_step_in_strict_rotation_in_the_calling_thread_and_record_their_waits():
    log = []
    results = run_interleaved({"a": _stepper(log, "a", 3), "b": _stepper(log, "b", 3), "c": _stepper(log, "c", 3)})
    assert [(n, s) for n, s, _ in log] == [(n, s) for s in range(3) for n in "abc"]
    assert {t for _, _, t in log} == {threading.get_ident()}  # one OS thread: one OpenMP team
    assert [results[n]["steps"] for n in "abc"] == [3, 3, 3]
    # each of a's steps waited for the two others' steps (2 x 2 ms); the last wait is a's own exit
    assert results["a"]["paused"] >= 2 * 2 * 0.002 * 0.9


def test_a_shorter_job_leaves_the_rotation_and_the_others_go_on():
    log = []
    run_interleaved({"short": _stepper(log, "short", 1), "long": _stepper(log, "long", 3)})
    assert [(n, s) for n, s, _ in log] == [("short", 0), ("long", 0), ("long", 1), ("long", 2)]


def test_a_failing_job_is_raised_after_the_others_finish():
    log = []

    def failing(callbacks):
        callbacks[0].on_train_batch_end(None, _Module(), None, None, 0)
        raise RuntimeError("broken run")

    with pytest.raises(RuntimeError, match="broken run"):
        run_interleaved({"bad": failing, "good": _stepper(log, "good", 3)})
    assert [(n, s) for n, s, _ in log] == [("good", 0), ("good", 1), ("good", 2)]


def test_each_job_keeps_its_gradient_mode_across_the_other_jobs_steps():
    seen = []

    def no_grad_job(callbacks):
        with torch.no_grad():
            yield_turn()
            seen.append(("no_grad", torch.is_grad_enabled()))

    def grad_job(callbacks):
        seen.append(("grad", torch.is_grad_enabled()))
        yield_turn()

    run_interleaved({"no_grad": no_grad_job, "grad": grad_job})
    # the second job starts with the caller's mode although the first is inside no_grad; the first
    # gets its no_grad back after the second's turn; the caller's mode is kept
    assert seen == [("grad", True), ("no_grad", False)]
    assert torch.is_grad_enabled()


def test_yield_turn_outside_a_job_is_an_error():
    with pytest.raises(RuntimeError, match="outside a job"):
        yield_turn()


def test_curve_callback_leaves_the_waits_out_of_the_training_time():
    """CurveCallback.train_seconds counts from batch end to batch end minus the probe's and the
    interleaving waits' seconds (untimed_seconds): a step that waited 50 ms for the other run's step
    counts only its own few milliseconds."""

    class Trainer:
        global_step = 1
        max_steps = 10

    times = {}

    def measured(callbacks):
        module = _Module()
        curve = CurveCallback(every=1000, num_views=0, chunk=64, preview_dir=None)
        curve.on_train_start(Trainer(), module)
        callbacks[0].on_train_batch_end(Trainer(), module, None, None, 0)  # waits for "slow"
        curve.on_train_batch_end(Trainer(), module, None, None, 0)
        times.update(paused=module.paused_seconds, untimed=untimed_seconds(module), train=curve.train_seconds)

    def slow(callbacks):
        time.sleep(0.05)

    run_interleaved({"measured": measured, "slow": slow})
    assert times["paused"] >= 0.045 and times["untimed"] == times["paused"]
    assert times["train"] < 0.03
