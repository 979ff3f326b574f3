"""DoF-NeRF's cost over NeRF's measured in one run (python -m benchmarks.method_cost): both methods
train interleaved at equal rays per step, the ratios and the lens search line, the control run, files."""

from __future__ import annotations

import json
import math

import pytest

from benchmarks import method_cost


@pytest.mark.slow
def test_quick_run_trains_both_methods_and_a_control_interleaved(tmp_path):
    out = tmp_path / "cost"
    assert method_cost.main(["--quick", "--control", "--threads", "1", "--out", str(out)]) == 0
    result = json.loads((out / "method_cost.json").read_text())
    (row,) = result["rows"]
    assert row["scene"] == "cards" and result["profile"] == "smoke"
    runs = {name: json.loads((out / "runs" / "cards" / name / "metrics.json").read_text())
            for name in ("nerf", "dof", "nerf_again")}
    assert runs["dof"]["identity"]["method"] == "dof" and runs["nerf"]["identity"]["method"] == "nerf"
    # equal rays per step: the random-ray batch is the joint step's patch
    patch = runs["dof"]["config"]["train"]["patch_size"]
    assert all(r["config"]["train"]["batch_rays"] == patch ** 2 for r in runs.values())
    assert math.isclose(row["ratio"], runs["dof"]["train_seconds"] / runs["nerf"]["train_seconds"])
    assert row["lens_search_seconds"] == runs["dof"]["lens_search_seconds"] > 0
    assert row["ratio_without_lens_search"] < row["ratio"]
    # the control trains the same configuration: the same losses, so the same PSNR
    assert runs["nerf_again"]["metrics"]["psnr"] == runs["nerf"]["metrics"]["psnr"]
    assert "control_ratio" in row and "control NeRF / NeRF" in (out / "method_cost.md").read_text()
    # the waits for the turn are not training time: each run's training is well under the wall time
    assert runs["nerf"]["train_seconds"] < runs["nerf"]["wall_seconds"]


def _metrics(train_seconds, lens=None, psnr=20.0):
    return {"train_seconds": train_seconds, "lens_search_seconds": lens, "steps": 100, "metrics": {"psnr": psnr},
            "timing_ms": {"pretrain_step_ms": 10.0, "joint_step_ms": 11.0, "scatter_overhead_ratio": 1.05}}


def test_scene_row_and_summary_compare_dof_with_nerf_and_the_control():
    phases = {"nerf": (10.0, 10.0), "dof": (10.0, 11.0)}
    row = method_cost.scene_row("deep", {"nerf": _metrics(100.0), "dof": _metrics(104.0, lens=2.0),
                                         "nerf_again": _metrics(101.0)}, phases)
    assert math.isclose(row["ratio"], 1.04) and math.isclose(row["ratio_without_lens_search"], 1.02)
    assert math.isclose(row["control_ratio"], 1.01)
    other = method_cost.scene_row("cards", {"nerf": _metrics(50.0), "dof": _metrics(55.0, lens=1.0)}, phases)
    assert "control_ratio" not in other
    s = method_cost.summary([row, other])
    assert math.isclose(s["max_ratio"], 1.1) and not s["target_met"]
    assert math.isclose(s["max_control_deviation"], 0.01)
    assert method_cost.summary([row])["target_met"]


def test_phase_step_ms_compares_the_same_window_of_the_run():
    """NeRF's steps are all labelled pretrain: its first pretrain_steps are compared with DoF-NeRF's
    pretraining, the rest with DoF-NeRF's joint steps (patch and in-focus ray steps together)."""
    nerf = {"pretrain_step_ms": [10.0, 10.0, 12.0, 20.0, 20.0, 22.0]}
    assert method_cost.phase_step_ms(nerf, 3, dof=False) == (10.0, 20.0)
    dof = {"pretrain_step_ms": [11.0, 11.0, 11.0], "joint_step_ms": [25.0, 25.0], "joint_rays_step_ms": [21.0]}
    assert method_cost.phase_step_ms(dof, 3, dof=True) == (11.0, 25.0)
    row = method_cost.scene_row("cards", {"nerf": _metrics(50.0), "dof": _metrics(55.0, lens=1.0)},
                                {"nerf": (10.0, 20.0), "dof": (11.0, 25.0)})
    assert math.isclose(row["pretrain_step_ratio"], 1.1) and math.isclose(row["joint_step_ratio"], 1.25)
    assert (row["dof_pretrain_step_ms"], row["dof_joint_step_ms"]) == (11.0, 25.0)  # the compared medians


@pytest.mark.parametrize("args,names", [(["--backbone", "nosuch"], "nosuch"), (["--set", "train.lr=abc"], "train.lr")])
def test_a_bad_option_ends_with_one_error_line_and_writes_nothing(tmp_path, args, names):
    import subprocess
    import sys

    out = tmp_path / "cost"
    done = subprocess.run([sys.executable, "-m", "benchmarks.method_cost", "--quick", "--out", str(out), *args],
                          cwd=method_cost.__file__.rsplit("/benchmarks/", 1)[0], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode != 0
    assert "Traceback" not in done.stderr and names in done.stderr
    assert not (out / "method_cost.json").exists()
