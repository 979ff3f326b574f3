"""Every experiment and sweep config composes; each sweep expands to the stated cells."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

import dofnerf.data.scenes.catalog as catalog
from dofnerf.config import CONF_DIR, compose, config_hash
from dofnerf.plugins import discover_plugins
from dofnerf.report.collect import expand_sweep, key_from_config

PAPER_CELLS = {2: 14, 3: 16, 4: 16, 5: 16, 6: 8}
BENCH_CELLS = {2: 4, 3: 4, 4: 4, 5: 4, 6: 8}
PAPER_SCENES = {
    2: {"amiya", "camera", "plant", "turtle", "kendo", "desk", "shelf"},
    3: {"fortress", "leaves", "room", "trex", "fern", "flower", "horns", "orchids"},
}
PAPER_SCENES[4] = PAPER_SCENES[5] = PAPER_SCENES[3]
PAPER_SCENES[6] = {"room", "camera"}
NEEDS_DSNERF = {"paper/synth_dof_dsnerf", "bench/dof_dsnerf"}


def _skip_without_dsnerf(name: str) -> None:
    """The dsnerf plugin ships in plugins/ and ``make test`` installs it: its absence is a failure."""
    if "dsnerf" in name or name.endswith("tab4"):
        assert "dsnerf" in {p.name for p in discover_plugins()}, (
            "backbone plugin 'dsnerf' is not installed: pip install --no-deps -e plugins/dofnerf-dsnerf (make test does)")


def _options(group: str) -> list[str]:
    root = CONF_DIR / group
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))


@pytest.fixture(autouse=True)
def _no_data_env(monkeypatch):
    for var in ("DOFNERF_DATA", "DOFNERF_REAL_DOF", "DOFNERF_SYNTH_DOF", "DOFNERF_LLFF"):
        monkeypatch.delenv(var, raising=False)


def test_experiment_and_sweep_files_exist():
    assert set(_options("experiment")) >= {
        "paper/real_dof", "paper/synth_dof", "paper/synth_dof_dsnerf", "paper/synth_aif", "paper/ablation_room",
        "paper/ablation_camera", "bench/dof", "bench/dof_dsnerf", "bench/aif"}
    assert set(_options("sweep")) == {f"{s}/tab{n}" for s in ("paper", "bench") for n in range(2, 7)} | {
        "suite/tuning", "suite/evaluation", "search/lens"}
    assert set(_options("cell")) == {"nerf", "aperture_only", "focus_only", "both"}


@pytest.mark.parametrize("name", _options("experiment"))
def test_experiment_composes(name):
    _skip_without_dsnerf(name)
    cfg = compose([f"experiment={name}"])
    assert cfg.hydra.runtime.choices.experiment == name
    plain = OmegaConf.to_container(cfg, resolve=False)
    plain.pop("hydra")
    OmegaConf.to_container(OmegaConf.create(plain), resolve=True)  # every interpolation resolves
    assert str(cfg.hydra.run.dir).startswith("runs/")  # the run folder resolves too
    suite = name.split("/")[0]
    if "dsnerf" in name:  # DS-NeRF's depth loss needs sparse points from the data layer
        assert cfg.data.sparse_points == ("colmap" if suite == "paper" else "groundtruth")
    if suite == "paper":
        assert cfg.hydra.runtime.choices.profile == "paper"
        assert cfg.data.kind == "folder" and cfg.data.factor == 8 and cfg.data.holdout == 8
        assert cfg.data.root == "???"  # no env var set: the loader's "data.root is not set" error applies
    else:
        assert cfg.hydra.runtime.choices.profile == "bench" and cfg.data.kind == "builtin"
        # the built-in tables run the grid backbone (the depth loss on the grid for Table 4)
        assert cfg.hydra.runtime.choices.backbone == ("dsgrid" if "dsnerf" in name else "grid")
        # with the MLP backbones, the bench profile is cpu at half length, with the cpu backbone sizes
        mlp = "dsnerf" if "dsnerf" in name else "nerf"
        bench = compose([f"experiment={name}", f"backbone={mlp}"])
        cpu = compose([f"experiment={name}", f"backbone={mlp}", "profile=cpu"])
        assert bench.train.steps * 2 == cpu.train.steps and bench.train.lr == cpu.train.lr
        assert bench.backbone.width == cpu.backbone.width and bench.backbone.n_coarse == cpu.backbone.n_coarse


def test_paper_protocol_details(monkeypatch):
    aif = compose(["experiment=paper/synth_aif"])
    assert (aif.data.train_mix, aif.data.layout, aif.train.steps, aif.train.pretrain_steps) == ("f11", "llff", 800000, 400000)
    real = compose(["experiment=paper/real_dof"])
    assert (real.data.train_mix, real.data.layout, real.train.steps, real.train.pretrain_steps) == ("alternate", "triplet", 400000, 200000)
    monkeypatch.setenv("DOFNERF_DATA", "/data/all")
    assert compose(["experiment=paper/synth_dof"]).data.root == "/data/all"
    monkeypatch.setenv("DOFNERF_SYNTH_DOF", "/data/synth")
    assert compose(["experiment=paper/synth_dof"]).data.root == "/data/synth"
    assert compose(["experiment=paper/synth_dof", "data.root=/x"]).data.root == "/x"


def test_missing_data_root_is_a_clear_error():
    from dofnerf.data.from_config import scene_folder
    from dofnerf.errors import ConfigError

    cfg = compose(["experiment=paper/real_dof"])
    with pytest.raises(ConfigError, match="data.root is not set"):
        scene_folder(cfg.data)


def test_bench_profile_override_wins():
    cfg = compose(["+sweep=bench/tab6", "profile=smoke", "+cell=focus_only", "data.scene=deep"])
    assert cfg.hydra.runtime.choices.profile == "smoke" and cfg.train.steps == 12 and cfg.data.holdout == 4
    assert (cfg.method.name, cfg.lens.learn_aperture, cfg.lens.learn_focus) == ("dof", False, True)


def test_table6_rows_freeze_at_the_released_constant_and_the_estimate_is_an_override():
    """Table 6's single rows freeze the other parameter at the paper's initial value (the released
    constant); lens.fixed_at=estimate is the other meaning; "both" and the lens rows alone keep the
    default (nothing frozen / the estimate), so Table 6's "both" cells stay Table 2's and 3's."""
    for cell in ("aperture_only", "focus_only"):
        assert compose(["+sweep=bench/tab6", f"+cell={cell}", "data.scene=deep"]).lens.fixed_at == "released"
        assert compose(["+sweep=paper/tab6", "experiment=paper/ablation_room", f"+cell={cell}"]).lens.fixed_at == "released"
        assert compose([f"+cell={cell}", "lens.fixed_at=estimate"]).lens.fixed_at == "estimate"
    assert compose(["lens=focus_only"]).lens.fixed_at == "estimate"
    assert config_hash(compose(["experiment=bench/dof", "+cell=both", "data.scene=deep"])) == config_hash(
        compose(["experiment=bench/dof", "method=dof", "data.scene=deep"]))


def _cells(suite: str, table: int, extra=()):
    name = f"{suite}/tab{table}"
    task = [f"+sweep={name}", *extra]
    cfg = compose(task)
    assert cfg.hydra.mode.name == "MULTIRUN"
    assert cfg.report.table == table and cfg.report.suite == suite
    params = OmegaConf.to_container(cfg.hydra.sweeper.params, resolve=False)
    return cfg, expand_sweep(params, task)


@pytest.mark.slow
@pytest.mark.parametrize("table", sorted(PAPER_CELLS))
def test_paper_sweep_cells(table):
    _skip_without_dsnerf(f"tab{table}")
    cfg, jobs = _cells("paper", table)
    assert len(jobs) == PAPER_CELLS[table]
    assert str(cfg.hydra.sweep.dir) == f"runs/sweeps/paper/tab{table}"
    keys, dirs = set(), set()
    for job in jobs:
        cell = compose(job)
        keys.add(key_from_config(cell))
        dirs.add(str(cell.hydra.sweep.subdir))
        assert cell.hydra.runtime.choices.profile == "paper"
    assert len(keys) == len(jobs) and len(dirs) == len(jobs), "cells must be distinct, in distinct folders"
    assert {k.scene for k in keys} == PAPER_SCENES[table]
    rows = {k.row for k in keys}
    assert rows == ({"baseline", "aperture_only", "focus_only", "both"} if table == 6 else {"baseline", "both"})
    assert {k.backbone for k in keys} == ({"dsnerf"} if table == 4 else {"nerf"})


@pytest.mark.parametrize("table", sorted(BENCH_CELLS))
def test_bench_sweep_cells(table):
    _skip_without_dsnerf(f"tab{table}")
    cfg, jobs = _cells("bench", table, ["profile=smoke"])
    assert len(jobs) == BENCH_CELLS[table]
    scenes = set()
    for job in jobs:
        cell = compose(job)
        assert cell.data.kind == "builtin" and cell.hydra.runtime.choices.profile == "smoke"
        assert cell.data.train_mix == ("f11" if table == 5 else "alternate")
        scenes.add(str(cell.data.scene))
    assert scenes == set(cfg.report.paper_scenes)


def test_bench_scenes_exist_in_catalog():
    names = set(catalog.SCENE_NAMES)
    for table in BENCH_CELLS:
        cfg = OmegaConf.load(CONF_DIR / "sweep" / "bench" / f"tab{table}.yaml")
        assert set(cfg.report.paper_scenes) <= names


def test_command_line_narrows_a_sweep_to_one_cell():
    task = ["+sweep=paper/tab2", "data.scene=kendo", "method=dof"]
    cfg = compose(task)
    jobs = expand_sweep(OmegaConf.to_container(cfg.hydra.sweeper.params, resolve=False), task)
    assert len(jobs) == 1 and "data.scene=kendo" in jobs[0] and "method=dof" in jobs[0]


def test_sweep_dirs_are_readable_and_deterministic():
    a = compose(["+sweep=paper/tab6", "experiment=paper/ablation_camera", "+cell=aperture_only"])
    b = compose(["+sweep=paper/tab6", "experiment=paper/ablation_camera", "+cell=aperture_only"])
    from dofnerf.config import config_hash

    assert a.hydra.sweep.subdir == b.hydra.sweep.subdir == f"triplet-camera/dof-nerf-aperture_only-paper-s0-h{config_hash(a)[:8]}"


def test_grid_bench_profile_takes_grid_cpus_joint_phase_at_equal_rays_per_step():
    """The built-in tables' grid (profile=bench) trains its joint phase as grid_cpu.yaml does (3x rate,
    parameter averages) on bench's schedule, with as many rays in a joint step as in a pretrain step (the
    cost table compares like with like); the MLP backbones keep profile cpu's lowered joint rate."""
    bench = compose(["experiment=bench/dof"])
    cpu = compose(["backbone=grid", "profile=cpu"])
    assert bench.hydra.runtime.choices.backbone == "grid" and bench.train.steps == 1500
    assert bench.train.joint_lr == cpu.train.joint_lr == 1.5e-2 and bench.train.joint_warmup_steps == 0
    assert bench.train.ema_decay == cpu.train.ema_decay == 0.98
    assert bench.train.batch_rays == bench.train.patch_size ** 2
    ds = compose(["experiment=bench/dof_dsnerf"])
    assert (ds.train.joint_lr, ds.train.ema_decay) == (bench.train.joint_lr, bench.train.ema_decay)
    mlp = compose(["experiment=bench/dof", "backbone=nerf"])
    assert mlp.train.joint_lr == 5.0e-4 and mlp.train.joint_warmup_steps == 200
