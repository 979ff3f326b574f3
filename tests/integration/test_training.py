"""The training core end to end on CPU (profile=smoke): both phases, resume across the phase boundary,
frozen-flag ablations, metrics.json, eval and render CLIs."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from dofnerf.config import compose
from dofnerf.runs.run import train_run
from dofnerf.testing.cli import run_cli

from .conftest import smoke_overrides

REQUIRED_METRIC_KEYS = {
    "identity", "metrics", "views", "steps", "wall_seconds", "timing_ms", "render_seconds_per_image",
    "peak_memory_mb", "device", "curve", "lens", "field_evals_per_ray",
}


def _train(tmp_path: Path, *extra: str) -> tuple[dict, Path]:
    cfg = compose(smoke_overrides(tmp_path, *extra))
    metrics = train_run(cfg)
    return metrics, Path(str(cfg.hydra.run.dir))


def _weights(run_dir: Path) -> dict[str, torch.Tensor]:
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    return ckpt["state_dict"]


def test_smoke_run_through_both_phases_writes_metrics(tmp_path):
    metrics, run_dir = _train(tmp_path)
    assert metrics["status"] == "finished"
    assert REQUIRED_METRIC_KEYS <= set(metrics)
    assert metrics["steps"] == 12
    # the field really trains (a dead field would leave the curve flat)
    assert metrics["curve"][-1]["psnr"] != metrics["curve"][0]["psnr"]
    identity = metrics["identity"]
    assert identity["method"] == "dof" and identity["backbone"] == "nerf" and identity["scene"] == "cards"
    assert identity["learn_aperture"] is True and identity["learn_focus"] is True
    assert len(identity["config_hash"]) == 16
    # both phases ran: pretrain and joint timings, the scatter ran in the joint phase
    timing = metrics["timing_ms"]
    assert timing["pretrain_step_ms"] > 0 and timing["joint_step_ms"] > 0
    assert metrics["lens_search_seconds"] > 0  # the lens search at the phase switch is timed once
    from dofnerf.ops.scatter_native import native_available

    # which scatter ran, for the step times: the kernel where it is built (the default on CPU)
    assert metrics["scatter_backend"] == ("native" if native_available() else "torch")
    assert "lens_search_ms" not in timing  # ... and recorded in one place
    assert metrics["lens"]["summary"]["scatter_steps"] + metrics["lens"]["summary"]["scatter_skipped_in_focus"] == 6
    # all-in-focus scores of every test view
    assert len(metrics["views"]) >= 1
    for view in metrics["views"]:
        assert 0 < view["psnr"] < 100 and -1 <= view["ssim"] <= 1
    # learned lens per training image with ground truth from the built-in scene
    rows = metrics["lens"]["per_image"]
    assert rows and all(r["K_true"] is not None and r["K_rel_error"] is not None for r in rows)
    # the file on disk is valid JSON and equals what was returned
    on_disk = json.loads((run_dir / "metrics.json").read_text())
    assert on_disk["metrics"] == metrics["metrics"]
    assert (run_dir / "renders").is_dir() and list((run_dir / "renders").glob("test_*.png"))
    assert list((run_dir / "previews").glob("step*.png"))
    assert (run_dir / "logs" / "csv-0" / "metrics.csv").is_file()
    # a rerun of a finished cell is skipped (returns the stored metrics)
    again, _ = _train(tmp_path)
    assert again["wall_seconds"] == metrics["wall_seconds"]


@pytest.mark.slow
def test_resume_across_phase_boundary_is_exact(tmp_path):
    full, full_dir = _train(tmp_path / "full")
    stopped, part_dir = _train(tmp_path / "part", "train.stop_at_step=4")
    assert stopped["status"] == "stopped" and stopped["steps"] == 4
    ckpt = torch.load(part_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert ckpt["global_step"] == 4  # pretrain_steps is 6: the resume crosses the phase boundary
    resumed, _ = _train(tmp_path / "part")
    assert resumed["steps"] == 12
    a, b = _weights(full_dir), _weights(part_dir)
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=f"{key} differs after resume")
    assert resumed["metrics"]["psnr"] == pytest.approx(full["metrics"]["psnr"], abs=1e-9)


@pytest.mark.parametrize("row,frozen,learned", [("aperture_only", "raw_focus", "raw_K"), ("focus_only", "raw_K", "raw_focus")])
@pytest.mark.slow
def test_frozen_lens_parameter_is_fixed_at_the_data_estimate(tmp_path, row, frozen, learned):
    """Table 6's "fixed" rows: the frozen parameter takes the data-driven estimate at the start of the
    joint phase (lens.fixed_at=estimate) and keeps it; it is not in the optimiser."""
    metrics, run_dir = _train(tmp_path, f"lens={row}")
    state = _weights(run_dir)
    init = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    estimate = metrics["lens"]["init"]
    assert estimate
    for index, found in estimate.items():
        index = int(index)
        if frozen == "raw_K":  # log parametrisation, one K per lens group (f4_obj and f4_bak share one)
            group = metrics["lens"]["per_image"][[r["index"] for r in metrics["lens"]["per_image"]].index(index)]["group"]
            assert float(torch.exp(state["lens.raw_K"][group])) == pytest.approx(found["K"], rel=1e-5)
        else:
            focus = float(torch.nn.functional.softplus(state["lens.raw_focus"][index]))
            assert focus == pytest.approx(found["focus_disparity"], rel=1e-5)
    from dofnerf.dof.lens import released_constant_lens

    K_released, focus_released = released_constant_lens("physical")
    assert all(abs(f["K"] - K_released) > 1e-3 and abs(f["focus_disparity"] - focus_released) > 1e-3
               for f in estimate.values())  # a real estimate, not the constant
    # the frozen one is not in the optimiser (the lens has its own, lens.optimizer=lazy_adam)
    opt_state = init["optimizer_states"][-1]
    names = [g["name"] for g in opt_state["param_groups"]]
    assert "lens" in names
    lens_group = opt_state["param_groups"][names.index("lens")]
    assert len(lens_group["params"]) == 1
    key = "learn_focus" if frozen == "raw_focus" else "learn_aperture"
    assert metrics["identity"][key] is False


@pytest.mark.slow
def test_released_constant_fixes_a_frozen_parameter_in_physical_units(tmp_path):
    """lens.fixed_at=released: the frozen focus keeps the released trainer's constant (raw 0.5 in its
    legacy units), converted into physical units, whatever the data-driven estimate says."""
    from dofnerf.dof.lens import released_constant_lens

    metrics, run_dir = _train(tmp_path, "lens=aperture_only", "lens.fixed_at=released")
    focus = torch.nn.functional.softplus(_weights(run_dir)["lens.raw_focus"])
    torch.testing.assert_close(focus, torch.full_like(focus, released_constant_lens("physical")[1]), rtol=1e-5, atol=0)


@pytest.mark.slow
def test_baseline_method_has_no_lens(tmp_path):
    metrics, _ = _train(tmp_path, "method=nerf")
    assert metrics["lens"] is None and metrics["identity"]["method"] == "nerf"
    assert metrics["scatter_backend"] is None  # no scatter without the DoF plug-in
    assert "joint_step_ms" not in metrics["timing_ms"]


@pytest.mark.slow
def test_in_focus_images_train_on_rays_in_the_joint_phase(tmp_path):
    """All-in-focus inputs whose lens init finds K = 0: every joint step trains the field on random rays
    of the in-focus images (the batches NeRF gets at those steps), and every in_focus_patch_every-th
    also scatters its patch for a lens-only gradient."""
    common = ("data.train_mix=f11", "method.in_focus_images_as_rays=true", "method.in_focus_patch_every=3",
              "lens.aperture_param=log", "lens.init_in_focus_tolerance=10.0")  # tolerance: K = 0 for sure
    metrics, run_dir = _train(tmp_path / "rays", *common)
    summary = metrics["lens"]["summary"]
    joint = 12 - 6  # smoke: steps 12, pretrain 6
    assert summary["in_focus_ray_steps"] == joint
    assert all(r["K"] < 1e-2 for r in metrics["lens"]["per_image"])
    assert "joint_rays_step_ms" in metrics["timing_ms"]
    logged = (run_dir / "logs" / "csv-0" / "metrics.csv").read_text()
    assert "loss/lens_patch" in logged  # joint steps 0 and 3: the lens-only patch loss
    off, _ = _train(tmp_path / "off", *common[:1], "method.in_focus_images_as_rays=false",
                    "lens.aperture_param=log", "lens.init_in_focus_tolerance=10.0")
    assert off["lens"]["summary"]["in_focus_ray_steps"] == 0
    blurred, _ = _train(tmp_path / "blurred", "method.in_focus_images_as_rays=true", "lens.init=constant",
                        "lens.init_K=18.0")
    assert blurred["lens"]["summary"]["in_focus_ray_steps"] == 0  # defocused images keep their patches


@pytest.mark.slow
def test_images_the_data_declares_sharp_start_in_focus_without_a_search(tmp_path, capsys):
    """lens.init_known_sharp: f11 training images of a triplet / built-in scene start at K = 0 without
    the search (none of them is rendered for it); off, the search decides for them (here: the in-focus
    rules off, so it gives a blur)."""
    metrics, _ = _train(tmp_path / "on", "data.train_mix=f11")
    init = metrics["lens"]["init"]
    assert init and all(row["K"] == 0.0 and row["in_focus"] and row["mse"] is None for row in init.values())
    assert "declared all-in-focus by the data" in capsys.readouterr().out
    assert metrics["lens"]["summary"]["in_focus_ray_steps"] == 12 - 6
    off, _ = _train(tmp_path / "off", "data.train_mix=f11", "lens.init_known_sharp=false",
                    "lens.init_in_focus_max_radius_px=0")
    assert all(row["mse"] is not None for row in off["lens"]["init"].values())
    assert "declared all-in-focus" not in capsys.readouterr().out
    # shallow-DoF inputs: nothing is declared sharp, every image is searched
    shallow, _ = _train(tmp_path / "shallow")
    assert all(row["mse"] is not None for row in shallow["lens"]["init"].values())


@pytest.mark.slow
def test_lens_init_sub_pixel_blur_counts_as_in_focus(tmp_path):
    """lens.init_in_focus_max_radius_px: a best blur whose largest radius is under the threshold is
    noise smoothing, K = 0 (here a threshold no blur reaches: every image in focus; 0: rule off)."""
    metrics, _ = _train(tmp_path / "on", "lens.init_in_focus_max_radius_px=1e6")
    init = metrics["lens"]["init"]
    assert init and all(row["K"] == 0.0 and row["best_blur_max_radius_px"] >= 0 for row in init.values())
    assert metrics["lens"]["summary"]["in_focus_ray_steps"] == 12 - 6
    off, _ = _train(tmp_path / "off", "lens.init=constant", "lens.init_K=8", "lens.init_in_focus_max_radius_px=1e6")
    assert off["lens"]["init"] is None  # constant init: no search, no in-focus decision
    assert off["lens"]["summary"]["in_focus_ray_steps"] == 0


@pytest.mark.slow
def test_all_in_focus_dof_trains_the_field_exactly_as_nerf(tmp_path):
    """Table 5's property by construction: when every training image is found in focus, DoF-NeRF's
    field gets NeRF's batches and updates (same seed), so the two fields end bit-identical; also with a
    joint-phase rate and warm-up set, which apply to patch steps only."""
    common = ("data.train_mix=f11", "train.joint_lr=1e-4", "train.joint_warmup_steps=3")
    _, nerf_dir = _train(tmp_path / "nerf", "method=nerf", *common)
    _, dof_dir = _train(tmp_path / "dof", *common, "method.in_focus_images_as_rays=true", "method.in_focus_patch_every=2",
                        "lens.aperture_param=log", "lens.init_in_focus_tolerance=10.0")
    nerf, dof = _weights(nerf_dir), _weights(dof_dir)
    field = [k for k in nerf if k.startswith("backbone.")]
    assert field and all(k in dof for k in field)
    for key in field:
        assert torch.equal(nerf[key], dof[key]), key


@pytest.mark.slow
def test_legacy_units_run(tmp_path):
    metrics, _ = _train(tmp_path, "method.units=legacy")
    assert metrics["status"] == "finished"
    assert all(r["units"] == "legacy" for r in metrics["lens"]["per_image"])


def _cli(module: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``python -m module *args`` (forked from the preloaded server: dofnerf.testing.cli)."""
    return run_cli(module, *args, cwd=cwd, timeout=600)


@pytest.mark.slow
def test_cli_train_eval_render(tmp_path):
    proc = _cli("dofnerf.cli.train", *smoke_overrides(tmp_path), "hydra/job_logging=disabled", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "done: dof on cards" in proc.stdout
    run_dir = next(tmp_path.rglob("metrics.json")).parent
    assert (run_dir / ".hydra" / "config.yaml").is_file()
    before = json.loads((run_dir / "metrics.json").read_text())

    proc = _cli("dofnerf.cli.eval", f"run_dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    after = json.loads((run_dir / "metrics.json").read_text())
    assert after["metrics"]["psnr"] == pytest.approx(before["metrics"]["psnr"], abs=1e-4)
    assert after["timing_ms"] == before["timing_ms"]

    out = tmp_path / "render"
    proc = _cli(
        "dofnerf.cli.render", f"run_dir={run_dir}", f"out={out}", "blades=6", "rotation_deg=15",
        "frames=4", "video_format=gif", cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert list(out.glob("view_*_dof.png")) and list(out.glob("view_*_aif.png"))
    assert (out / "focus_sweep.gif").is_file() and (out / "aperture_sweep.gif").is_file()
    lens = json.loads((out / "lens.json").read_text())
    assert lens["blades"] == 6
    # neither CLI leaves a Hydra job log in the user's working folder
    assert not (tmp_path / "eval.log").exists() and not (tmp_path / "render.log").exists()

    proc = _cli("dofnerf.cli.render", f"run_dir={run_dir}", f"out={out}", "blades=2", cwd=tmp_path)
    assert proc.returncode == 2 and "blades=2" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_main_job_prints_the_comparison_table(tmp_path, capfd, monkeypatch):
    """`make run`'s job, at smoke size: both methods train (each its own dofnerf-train process) and the
    table names both with their renders; the printed PSNRs and gain are those of the runs' metrics.json."""
    from dofnerf.cli.main_job import run
    from dofnerf.runs.record import MetricsRecord

    monkeypatch.chdir(tmp_path)
    assert run(smoke_overrides(tmp_path)) == 0
    out = capfd.readouterr().out
    assert "DoF-NeRF vs NeRF, all-in-focus test views" in out
    lines = [line for line in out.splitlines() if line.startswith(("nerf ", "dof "))]
    assert len(lines) == 2 and all("renders" in line for line in lines)
    psnr = {}
    for line in lines:
        method, printed, *_, renders = line.split()
        record = MetricsRecord.read(Path(renders).parent)
        assert record.identity.method == method and printed == f"{record.metrics.psnr:.3f}"
        psnr[method] = record.metrics.psnr
    gain = re.search(r"DoF-NeRF gain: ([+-][0-9.]+) dB PSNR", out)
    assert gain is not None and gain.group(1) == f"{psnr['dof'] - psnr['nerf']:+.3f}"


def test_run_config_without_aperture_param_loads_as_softplus(tmp_path):
    """Runs saved before lens.aperture_param existed were trained with softplus: eval / render of such
    a run must read its raw_K as softplus, not as the new default's log."""
    from dofnerf.data.from_config import load_scene_from_config
    from dofnerf.data.scene import scene_info_for
    from dofnerf.runs.load import saved_module_config
    from dofnerf.train.module import DofNerfModule

    cfg = compose(smoke_overrides(tmp_path))
    saved = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))  # as .hydra/config.yaml reads
    assert saved.lens.aperture_param == "log"  # the current default
    del saved.lens["aperture_param"]
    scene = load_scene_from_config(cfg.data)
    module = DofNerfModule(saved_module_config(saved), scene_info_for(scene), scene.num_images)
    assert module.lens.aperture_param == "softplus"


def test_optimizer_takes_the_backbones_adam_settings_and_config_overrides(tmp_path):
    """Backbone groups get Backbone.adam_defaults() (the grid: instant-ngp's beta2 0.99, eps 1e-15) unless
    train.adam_betas / train.adam_eps say otherwise; the lens group keeps the framework's settings (in its
    own LazyAdam under lens.optimizer=lazy_adam, the default; in the field's Adam under lens.optimizer=adam);
    the field's Adam runs fused on CPU."""
    from dofnerf.config import module_config
    from dofnerf.data.from_config import load_scene_from_config
    from dofnerf.data.scene import scene_info_for
    from dofnerf.train.module import DofNerfModule
    from dofnerf.train.optim import FRAMEWORK_ADAM

    def groups(*overrides):
        cfg = compose(smoke_overrides(tmp_path, *overrides))
        scene = load_scene_from_config(cfg.data)
        module = DofNerfModule(module_config(cfg), scene_info_for(scene), scene.num_images)
        from dofnerf.dof.lazy_adam import LazyAdam

        optimizers = module.configure_optimizers()
        optimizers = optimizers if isinstance(optimizers, list) else [optimizers]
        assert optimizers[0].defaults["fused"]
        lens_adam = "lens.optimizer=adam" in overrides
        assert len(optimizers) == (1 if lens_adam else 2)
        if not lens_adam:
            assert isinstance(optimizers[1], LazyAdam) and [g["name"] for g in optimizers[1].param_groups] == ["lens"]
        return {g["name"]: (tuple(g["betas"]), g["eps"]) for o in optimizers for g in o.param_groups}

    nerf = groups()
    assert set(nerf.values()) == {(FRAMEWORK_ADAM["betas"], FRAMEWORK_ADAM["eps"])}
    assert groups("lens.optimizer=adam") == nerf
    grid = groups("backbone=grid")
    assert grid["lens"] == (FRAMEWORK_ADAM["betas"], FRAMEWORK_ADAM["eps"])
    assert {v for k, v in grid.items() if k != "lens"} == {((0.9, 0.99), 1e-15)}
    custom = groups("backbone=grid", "train.adam_betas=[0.8,0.95]", "train.adam_eps=1e-6")
    assert {v for k, v in custom.items() if k != "lens"} == {((0.8, 0.95), 1e-6)}
    assert custom["lens"] == grid["lens"]


@pytest.mark.slow
def test_grid_run_evaluates_and_saves_the_averages(tmp_path):
    """A grid smoke run with train.ema_decay: the checkpoint keeps raw parameters and their averages, a
    loaded run evaluates the averages, and they are what the run's final PSNR was measured on; the
    upsampling steps restart the averages (GridBackbone.on_train_step returns True there)."""
    from dofnerf.runs.evaluate import evaluate_views
    from dofnerf.runs.load import load_run
    from dofnerf.runs.run import train_run

    cfg = compose(smoke_overrides(tmp_path, "backbone=grid", "method=nerf", "train.ema_decay=0.9"))
    metrics = train_run(cfg)
    run_dir = Path(str(cfg.hydra.run.dir))
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    state = ckpt["state_dict"]
    raw = state["backbone.decoder.color_net.0.weight"]
    avg = state["parameter_ema.avg__decoder__color_net__0__weight"]
    assert not torch.equal(raw, avg)
    # 12 steps, last upsample at step 4 (grid_smoke): the averages restarted there, 8 updates since
    assert int(state["parameter_ema.updates_since_reset"]) == 12 - 4
    _, scene, module = load_run(run_dir)
    assert torch.equal(module.backbone.decoder.color_net[0].weight, avg)
    result = evaluate_views(module.backbone, scene, scene.test_ids.tolist(), chunk=4096)
    assert result["psnr"] == pytest.approx(metrics["metrics"]["psnr"], abs=1e-6)
    # the raw parameters give a different picture: the test above could fail
    module.load_state_dict(state, strict=False)
    raw_result = evaluate_views(module.backbone, scene, scene.test_ids.tolist(), chunk=4096)
    assert raw_result["psnr"] != pytest.approx(result["psnr"], abs=1e-6)


@pytest.mark.slow
def test_resume_with_parameter_averages_is_exact(tmp_path):
    """train.ema_decay: the averages are checkpoint state, so a resumed run continues them exactly."""
    extra = ("backbone=grid", "method=nerf", "train.ema_decay=0.9")
    _, full_dir = _train(tmp_path / "full", *extra)
    _train(tmp_path / "part", *extra, "train.stop_at_step=3")  # before grid_smoke's upsample at step 4
    _, part_dir = _train(tmp_path / "part", *extra)
    a, b = _weights(full_dir), _weights(part_dir)
    assert any(k.startswith("parameter_ema.") for k in a) and a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=f"{key} differs after resume")
