"""Cells shared by several tables are trained once: ``reuse_from`` copies a finished run whose config
hash equals the new run's (what the built-in bench sweeps set)."""

from __future__ import annotations

import pytest
import json

from omegaconf import OmegaConf

from dofnerf.config import compose, config_hash
from dofnerf.runs.folder import find_finished_twin, resolve_run_dir
from dofnerf.runs.record import METRICS_FILE
from dofnerf.runs.run import train_run


def _cfg(tmp_path, *extra):
    return compose(["profile=smoke", f"output_root={tmp_path / 'runs'}", "trainer.enable_progress_bar=false", *extra])


def _fake_finished(folder, cfg):
    (folder / "renders").mkdir(parents=True)
    (folder / "renders" / "test_000.png").write_bytes(b"png")
    (folder / "checkpoints").mkdir()
    (folder / "checkpoints" / "last.ckpt").write_bytes(b"ckpt")
    metrics = {"status": "finished", "identity": {"config_hash": config_hash(cfg), "run_dir": str(folder)},
               "metrics": {"psnr": 20.0}}
    (folder / METRICS_FILE).write_text(json.dumps(metrics))


def test_hash_ignores_sweep_bookkeeping_but_not_training_keys(tmp_path):
    plain = _cfg(tmp_path)
    booked = _cfg(tmp_path, "+report.table=6", f"reuse_from={tmp_path}", "run_name=elsewhere")
    assert config_hash(plain) == config_hash(booked)
    assert config_hash(plain) != config_hash(_cfg(tmp_path, "train.lr=1e-3"))


def test_a_key_added_later_leaves_the_hash_at_its_neutral_value_only(tmp_path):
    from dofnerf.config.identity import HASH_NEUTRAL_DEFAULTS, hashed_config

    plain = _cfg(tmp_path, "method=dof")
    # keys whose default changed after they were added: their default trains differently, so it is hashed
    changed_defaults = {"lens.init_placement": "depth"}
    for dotted, neutral in HASH_NEUTRAL_DEFAULTS.items():
        # every other key's default is still its neutral value
        assert OmegaConf.select(plain, dotted) == changed_defaults.get(dotted, neutral)
        # at the neutral value (the one the runs before the key trained with) the key is left out
        value = str(neutral).lower() if isinstance(neutral, bool) else str(neutral)
        at_neutral = _cfg(tmp_path, "method=dof", f"{dotted}={value}")
        assert OmegaConf.select(at_neutral, dotted) == neutral
        head, _, leaf = dotted.rpartition(".")
        assert leaf not in OmegaConf.select(OmegaConf.create(hashed_config(at_neutral)), head)
    for dotted, default in changed_defaults.items():
        assert OmegaConf.select(OmegaConf.create(hashed_config(plain)), dotted) == default
        neutral = str(HASH_NEUTRAL_DEFAULTS[dotted])
        assert config_hash(plain) != config_hash(_cfg(tmp_path, "method=dof", f"{dotted}={neutral}"))
    changed = _cfg(tmp_path, "method=dof", "lens.init_field_blur=mean")
    assert config_hash(changed) != config_hash(plain)
    assert hashed_config(changed)["lens"]["init_field_blur"] == "mean"
    detached = _cfg(tmp_path, "method=dof", "method.depth_gradient=false")
    assert config_hash(detached) != config_hash(plain)
    assert hashed_config(detached)["method"]["depth_gradient"] is False


@pytest.mark.slow
def test_reuse_copies_the_twin_instead_of_training(tmp_path):
    root = tmp_path / "runs" / "sweeps"
    cfg = _cfg(tmp_path, f"reuse_from={root}")
    twin = root / "tab3" / "cell"
    _fake_finished(twin, cfg)
    other = root / "tab2" / "cell"  # a finished run of another config: never picked
    _fake_finished(other, _cfg(tmp_path, "train.lr=1e-3"))
    assert find_finished_twin(cfg, root, resolve_run_dir(cfg)) == twin

    metrics = train_run(cfg)  # would take seconds and write checkpoints if it trained

    run_dir = resolve_run_dir(cfg)
    assert metrics["reused_from"] == str(twin) and metrics["metrics"]["psnr"] == 20.0
    saved = json.loads((run_dir / METRICS_FILE).read_text())
    assert saved["identity"]["run_dir"] == str(run_dir) and saved["reused_from"] == str(twin)
    assert (run_dir / "renders" / "test_000.png").read_bytes() == b"png"
    assert not (run_dir / "checkpoints").exists()  # checkpoints are not copied
    assert (run_dir / ".hydra" / "config.yaml").is_file()  # dofnerf-eval / -render can load the cell
    assert OmegaConf.load(run_dir / ".hydra" / "config.yaml").data.scene == cfg.data.scene


def test_unfinished_unreadable_or_absent_runs_are_never_reused(tmp_path):
    root = tmp_path / "runs" / "sweeps"
    cfg = _cfg(tmp_path, f"reuse_from={root}")
    stopped = root / "tab3" / "cell"
    stopped.mkdir(parents=True)
    (stopped / METRICS_FILE).write_text(json.dumps({"status": "stopped", "identity": {"config_hash": config_hash(cfg)}}))
    (root / "tab3" / "broken").mkdir()
    (root / "tab3" / "broken" / METRICS_FILE).write_text("{not json")
    assert find_finished_twin(cfg, root, resolve_run_dir(cfg)) is None
    assert find_finished_twin(cfg, tmp_path / "absent", resolve_run_dir(cfg)) is None
