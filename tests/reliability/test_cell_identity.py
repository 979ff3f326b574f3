"""Cell identity = configuration: every key that changes training gets its own run folder; a finished
cell is skipped only when its stored config hash equals the one asked for; a folder or a checkpoint of
another configuration is never reused (one clear error naming the folders and the keys that differ),
and ``force=true`` overwrites it."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import torch

from dofnerf.config import compose, config_differences, config_hash, run_name_suffix
from dofnerf.errors import DofnerfError
from dofnerf.runs.folder import RUN_CONFIG_FILE, check_checkpoint, resolve_run_dir, run_identity
from dofnerf.runs.run import train_run
from dofnerf.testing.cli import run_cli

BASE = ("profile=smoke", "trainer.enable_progress_bar=false", "threads=1")


def _cfg(tmp_path: Path, *extra: str):
    return compose([*BASE, f"output_root={tmp_path / 'runs'}", *extra])


def test_every_training_key_changes_the_run_folder(tmp_path):
    base = resolve_run_dir(_cfg(tmp_path))
    seen = {base}
    for override in ("train.lr=1e-3", "method.gamma=4", "data.train_mix=f4_obj", "lens.lr=0.1", "backbone.width=8",
                     "train.patch_size=6"):
        folder = resolve_run_dir(_cfg(tmp_path, override))
        assert folder not in seen, override
        seen.add(folder)
        key = override.split("=")[0]
        assert key in folder.name  # readable: the override the name did not say yet
    # keys that do not change training keep the folder
    for override in ("threads=2", "trainer.enable_progress_bar=true", "train.stop_at_step=3", "resume=false",
                     "force=true"):
        assert resolve_run_dir(_cfg(tmp_path, override)) == base, override


def test_run_name_hash_is_the_config_hash_and_names_stay_short(tmp_path):
    cfg = _cfg(tmp_path, "train.lr=1e-3", "data.root=/some/long path/with spaces" + "x" * 80)
    suffix = run_name_suffix(cfg)
    assert suffix.endswith(f"-h{config_hash(cfg)[:8]}")
    assert "/" not in suffix and " " not in suffix and len(suffix) < 90


def test_config_differences_list_changed_added_and_removed_keys():
    diffs = config_differences({"a": {"b": 1, "c": 2}, "d": 3}, {"a": {"b": 1, "c": 5}, "e": 4})
    assert diffs == [("a.c", 2, 5), ("d", 3, "<absent>"), ("e", "<absent>", 4)]


@pytest.mark.slow
def test_a_folder_of_another_configuration_is_refused_then_overwritten_with_force(tmp_path):
    first = train_run(_cfg(tmp_path, "run_name=fixed", "train.lr=1e-3"))
    folder = tmp_path / "runs" / "fixed"
    assert json.loads((folder / RUN_CONFIG_FILE).read_text())["config_hash"] == first["identity"]["config_hash"]
    with pytest.raises(DofnerfError) as info:
        train_run(_cfg(tmp_path, "run_name=fixed", "train.lr=5e-3"))
    message = str(info.value)
    assert str(folder) in message and "train.lr: 0.001 -> 0.005" in message and "force=true" in message
    # the refused launch changed nothing
    assert json.loads((folder / "metrics.json").read_text())["identity"]["config_hash"] == first["identity"]["config_hash"]
    forced = train_run(_cfg(tmp_path, "run_name=fixed", "train.lr=5e-3", "force=true"))
    assert forced["identity"]["config_hash"] != first["identity"]["config_hash"]
    assert forced["metrics"]["psnr"] != first["metrics"]["psnr"]
    assert forced["config"]["train"]["lr"] == 5e-3
    # the same configuration again: skipped, the stored metrics returned
    again = train_run(_cfg(tmp_path, "run_name=fixed", "train.lr=5e-3"))
    assert again["wall_seconds"] == forced["wall_seconds"]


@pytest.mark.slow
def test_a_checkpoint_of_another_configuration_is_never_resumed(tmp_path):
    stopped = train_run(_cfg(tmp_path, "train.stop_at_step=4"))
    assert stopped["status"] == "stopped"
    ckpt = next((tmp_path / "runs").rglob("last.ckpt"))
    saved = torch.load(ckpt, map_location="cpu", weights_only=False)
    assert saved["dofnerf"]["config_hash"] == config_hash(_cfg(tmp_path))
    check_checkpoint(str(ckpt), run_identity(_cfg(tmp_path)))  # same configuration: accepted
    other = run_identity(_cfg(tmp_path, "train.lr=1e-3"))
    with pytest.raises(DofnerfError, match=r"another configuration .*train\.lr"):
        check_checkpoint(str(ckpt), other)
    with pytest.raises(DofnerfError, match="another configuration"):
        train_run(_cfg(tmp_path, "train.lr=1e-3", f"resume={ckpt}"))
    # the checkpoint's own configuration resumes it to the end
    done = train_run(_cfg(tmp_path))
    assert done["status"] == "finished" and done["steps"] == 12


@pytest.mark.slow
def test_a_sweep_over_a_plain_key_trains_one_cell_per_value_and_a_relaunch_trains_nothing(tmp_path):
    out_root = tmp_path / "runs"
    cmd = ["dofnerf.cli.train", "-m", "method=dof", *BASE, "train.lr=1e-3,5e-3",
           "method.gamma=2,4", f"output_root={out_root}", "hydra/job_logging=disabled"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    first = run_cli(*cmd, env=env, cwd=tmp_path, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    metrics = sorted(out_root.rglob("metrics.json"))
    assert len(metrics) == 4
    records = [json.loads(p.read_text()) for p in metrics]
    assert len({r["identity"]["config_hash"] for r in records}) == 4
    assert {(r["config"]["train"]["lr"], r["config"]["method"]["gamma"]) for r in records} == {
        (1e-3, 2.0), (1e-3, 4.0), (5e-3, 2.0), (5e-3, 4.0)}
    assert len({r["metrics"]["psnr"] for r in records}) == 4  # four trainings, not one reported four times
    again = run_cli(*cmd, env=env, cwd=tmp_path, timeout=600)
    assert again.returncode == 0
    text = again.stdout + again.stderr
    assert text.count("already finished") == 4 and "lens init" not in text  # nothing trained
