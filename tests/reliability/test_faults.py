"""Faults: the watchdog stops on the first non-finite value; kills lose at most one checkpoint interval
and resumed runs end exactly where an uninterrupted run does; writes are atomic; corrupt checkpoints get
a clear message."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from dofnerf.config import compose
from dofnerf.io import atomic_write_bytes
from dofnerf.runs.run import train_run
from dofnerf.testing.cli import run_cli, start_cli
from dofnerf.train.watchdog import NonFiniteError, first_nonfinite

from tests.integration.conftest import smoke_overrides


def _poison_nerf_training_forward(monkeypatch, from_call: int, poison) -> None:
    """From the ``from_call``-th training forward on, NeRF's rgb goes through ``poison``."""
    from dofnerf.backbones.nerf.model import NeRFBackbone

    original = NeRFBackbone.forward
    calls = {"n": 0}

    def poisoned(self, rays, *, training=False):
        out = original(self, rays, training=training)
        if training:
            calls["n"] += 1
            if calls["n"] >= from_call:
                out.rgb = poison(out.rgb)
        return out

    monkeypatch.setattr(NeRFBackbone, "forward", poisoned)


@pytest.mark.slow
def test_watchdog_stops_on_first_nonfinite_loss(tmp_path, monkeypatch):
    _poison_nerf_training_forward(monkeypatch, 3, lambda rgb: rgb * float("nan"))
    cfg = compose(smoke_overrides(tmp_path))
    with pytest.raises(NonFiniteError) as info:
        train_run(cfg)
    message = str(info.value)
    assert "step 2" in message and "loss (rgb" in message
    assert "debug checkpoint" in message
    assert list(Path(str(cfg.hydra.run.dir)).rglob("debug-nonfinite-step2.ckpt"))
    assert not (Path(str(cfg.hydra.run.dir)) / "metrics.json").exists()


def test_first_nonfinite_names_the_tensor_and_ignores_an_overflowing_sum():
    finite = ("a", torch.ones(4))
    assert first_nonfinite([]) is None
    assert first_nonfinite([finite, ("b", torch.zeros(2, 3))]) is None
    assert first_nonfinite([finite, ("b", torch.tensor([1.0, float("nan")]))]) == "b"
    assert first_nonfinite([("c", torch.tensor([float("inf")])), ("d", torch.tensor([float("-inf")]))]) == "c"
    # the guarded case of the fast path: finite values whose total overflows float32 are not reported
    huge = torch.full((4,), 3.0e38)
    assert not torch.isfinite(huge.sum())
    assert first_nonfinite([("big", huge), finite]) is None


@pytest.mark.slow
def test_watchdog_stops_on_first_nonfinite_gradient(tmp_path, monkeypatch):
    # a finite forward with a NaN gradient: sqrt(|x - x|) * 0 at 0 has derivative 0 * inf = nan
    _poison_nerf_training_forward(monkeypatch, 2, lambda rgb: rgb + (rgb - rgb.detach()).abs().sqrt() * 0.0)
    cfg = compose(smoke_overrides(tmp_path))
    with pytest.raises(NonFiniteError) as info:
        train_run(cfg)
    assert "step 1" in str(info.value) and "gradient of backbone." in str(info.value)


def _train_cmd(tmp_path: Path, *extra: str) -> list[str]:
    """The module and arguments of ``python -m dofnerf.cli.train`` for the kill test."""
    return [
        "dofnerf.cli.train", *smoke_overrides(tmp_path),
        "train.steps=40", "train.pretrain_steps=20", "checkpoint.every_steps=5", "eval.curve_every=10",
        "trainer.deterministic=true", "hydra/job_logging=disabled", *extra,
    ]


def _last_step(run_root: Path) -> int:
    steps = []
    for ckpt in run_root.rglob("step*.ckpt"):
        try:
            steps.append(int(ckpt.stem[4:]))
        except ValueError:
            pass
    return max(steps, default=0)


def _assert_bit_equal(a, b, where: str) -> None:
    """Nested dicts / lists of tensors and numbers are identical (tensors bit for bit)."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            _assert_bit_equal(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_bit_equal(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


@pytest.mark.slow
def test_sigkill_at_random_steps_then_resume_matches_uninterrupted(tmp_path):
    env = dict(os.environ)
    ref_root, kill_root = tmp_path / "ref", tmp_path / "killed"
    # the reference in a fresh interpreter, the killed and resumed runs forked from dofnerf.testing.cli's
    # preloaded server: bit-equal results also show that the two ways of starting a command agree
    ref = subprocess.run([sys.executable, "-m", *_train_cmd(ref_root)], capture_output=True, text=True, env=env,
                         timeout=600)
    assert ref.returncode == 0, ref.stderr[-3000:]
    ref_metrics = json.loads(next(ref_root.rglob("metrics.json")).read_text())

    rng = __import__("random").Random(0)
    kills = 0
    early_copy = None
    for target in sorted(rng.sample(range(6, 36), 3)):
        proc = start_cli(*_train_cmd(kill_root), env=env)
        deadline = time.time() + 300
        while time.time() < deadline and _last_step(kill_root) < target and proc.poll() is None:
            time.sleep(0.05)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills += 1
        lost = _last_step(kill_root)
        if early_copy is None and kills:
            early_copy = tmp_path / "after-first-kill.ckpt"
            early_copy.write_bytes(next(kill_root.rglob("last.ckpt")).read_bytes())
        print(f"[reliability] SIGKILL (target step {target}) within 50 ms of the checkpoint at step {lost}: "
              f"the rerun resumes from step {lost} (checkpoint every 5 steps)")
        assert target - lost < 5 + 5  # at most one checkpoint interval (plus polling slack) is lost
    assert kills >= 2
    final = run_cli(*_train_cmd(kill_root), env=env, timeout=600)
    assert final.returncode == 0, final.stderr[-3000:]
    metrics = json.loads(next(kill_root.rglob("metrics.json")).read_text())
    assert metrics["steps"] == ref_metrics["steps"] == 40
    assert metrics["metrics"]["psnr"] == pytest.approx(ref_metrics["metrics"]["psnr"], abs=1e-9)
    assert metrics["metrics"]["ssim"] == pytest.approx(ref_metrics["metrics"]["ssim"], abs=1e-9)
    # PSNR alone can be blind (a smoke-size field whose fine network starts dead renders black whatever
    # the training did), so compare every trained weight, the lens and the optimiser step too: bit-equal.
    ref_state = torch.load(next(ref_root.rglob("last.ckpt")), map_location="cpu", weights_only=False)
    kill_state = torch.load(next(kill_root.rglob("last.ckpt")), map_location="cpu", weights_only=False)
    assert ref_state["global_step"] == kill_state["global_step"]
    assert ref_state["state_dict"].keys() == kill_state["state_dict"].keys()
    for name, value in ref_state["state_dict"].items():
        assert torch.equal(value, kill_state["state_dict"][name]), name
    _assert_bit_equal(ref_state["optimizer_states"], kill_state["optimizer_states"], "optimizer_states")
    early_state = torch.load(early_copy, map_location="cpu", weights_only=False)
    changed = sum(not torch.equal(v, ref_state["state_dict"][k]) for k, v in early_state["state_dict"].items())
    assert changed > 0  # the weights moved after the first kill: the comparison is not vacuous
    print(f"[reliability] resumed weights bit-equal to uninterrupted ({len(ref_state['state_dict'])} tensors, "
          f"{changed} of them changed after the first kill at step {early_state['global_step']})")
    print(f"[reliability] {kills} kills survived; resumed PSNR {metrics['metrics']['psnr']!r} vs uninterrupted "
          f"{ref_metrics['metrics']['psnr']!r} (difference {metrics['metrics']['psnr'] - ref_metrics['metrics']['psnr']:.3g})")


@pytest.mark.slow
def test_corrupt_checkpoint_gets_a_clear_message(tmp_path):
    cfg = compose(smoke_overrides(tmp_path))
    run_dir = Path(str(cfg.hydra.run.dir))
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "last.ckpt").write_bytes(b"not a checkpoint")
    proc = run_cli("dofnerf.cli.train", *smoke_overrides(tmp_path), "hydra/job_logging=disabled", timeout=600)
    assert proc.returncode == 2
    assert "last.ckpt" in proc.stderr and "corrupt" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_atomic_write_survives_a_kill_mid_write(tmp_path):
    target = tmp_path / "metrics.json"
    atomic_write_bytes(target, b'{"old": true}')
    script = (
        "import time, sys\n"
        "from dofnerf.io import atomic_write\n"
        "def slow(p):\n"
        "    with open(p, 'wb') as f:\n"
        "        f.write(b'{\"new\": tr'); f.flush(); print('writing', flush=True); time.sleep(30)\n"
        f"atomic_write({str(target)!r}, slow)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert json.loads(target.read_text()) == {"old": True}
