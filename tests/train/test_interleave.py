"""Interleaved training runs (dofnerf.train.interleave): strict round-robin turns, one worker at a time,
finished or failed runs leaving the rotation, and the waits kept out of a run's training time."""

from __future__ import annotations

import threading
import time

import pytest

from dofnerf.train.callbacks import CurveCallback, untimed_seconds
from dofnerf.train.interleave import InterleavedSteps, TurnTaking, run_interleaved


class _Module:
    probe_seconds = 0.0


def _stepper(log: list, name: str, steps: int, busy: list):
    """A job that 'trains' ``steps`` steps: each records its name, checks nobody else is inside, and
    passes the turn through the callback as a trainer would after every step."""

    def job(callbacks):
        (callback,) = callbacks
        module = _Module()
        for step in range(steps):
            assert not busy, f"{name} stepped while {busy} was inside"
            busy.append(name)
            log.append((name, step))
            time.sleep(0.002)
            busy.remove(name)
            callback.on_train_batch_end(None, module, None, None, step)
        return {"steps": steps, "paused": module.paused_seconds}

    return job


def test_jobs_step_in_strict_rotation_one_at_a_time_and_record_their_waits():
    log, busy = [], []
    results = run_interleaved({"a": _stepper(log, "a", 3, busy), "b": _stepper(log, "b", 3, busy),
                               "c": _stepper(log, "c", 3, busy)})
    assert log == [(n, s) for s in range(3) for n in "abc"]
    assert [results[n]["steps"] for n in "abc"] == [3, 3, 3]
    # every step of a waited for the two others' steps (>= 2 x 2 ms each); the pauses are recorded
    assert results["a"]["paused"] >= 3 * 2 * 0.002 * 0.9


def test_a_shorter_job_leaves_the_rotation_and_the_others_go_on():
    log, busy = [], []
    run_interleaved({"short": _stepper(log, "short", 1, busy), "long": _stepper(log, "long", 3, busy)})
    assert log == [("short", 0), ("long", 0), ("long", 1), ("long", 2)]


def test_a_failing_job_is_raised_after_the_others_finish():
    log, busy = [], []

    def failing(callbacks):
        raise RuntimeError("broken run")

    with pytest.raises(RuntimeError, match="broken run"):
        run_interleaved({"bad": failing, "good": _stepper(log, "good", 2, busy)})
    assert log == [("good", 0), ("good", 1)]  # the good run was not left waiting for the failed one


def test_turn_taking_rejects_a_pass_by_a_participant_without_the_turn_and_bad_names():
    turns = TurnTaking(["x", "y"])
    assert turns.current == "x"
    with pytest.raises(RuntimeError, match="does not hold"):
        turns.pass_turn("y")
    turns.leave("x")
    assert turns.current == "y"
    turns.leave("y")
    assert turns.current is None
    with pytest.raises(ValueError, match="distinct"):
        TurnTaking(["x", "x"])


def test_curve_callback_leaves_the_waits_out_of_the_training_time():
    """CurveCallback.train_seconds counts from batch end to batch end minus the probe's and the
    interleaving waits' seconds (untimed_seconds): a step that waited 50 ms for its turn counts only
    its own few milliseconds."""

    class Trainer:
        global_step = 1
        max_steps = 10

    module = _Module()
    module.paused_seconds = 0.0
    curve = CurveCallback(every=1000, num_views=0, chunk=64, preview_dir=None)
    curve.on_train_start(Trainer(), module)
    turns = TurnTaking(["me", "other"])
    callback = InterleavedSteps(turns, "me")
    releaser = threading.Timer(0.05, lambda: turns.pass_turn("other"))
    releaser.start()
    callback.on_train_batch_end(Trainer(), module, None, None, 0)  # passes, waits ~50 ms for "other"
    releaser.join()
    curve.on_train_batch_end(Trainer(), module, None, None, 0)
    assert module.paused_seconds >= 0.045
    assert untimed_seconds(module) == module.paused_seconds
    assert curve.train_seconds < 0.03
