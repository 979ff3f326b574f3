"""Lens estimation against ground truth, on fields pretrained to the switch (no joint phase).

    python -m benchmarks.lens_estimation [--scenes tuning|evaluation|proc-0,proc-1,...] [--backbone grid]
        [--profile cpu] [--out DIR] [--variants default,mse,radius05,...] [-- overrides]

For every scene: trains the backbone with the DoF plug-in up to the switch to the joint phase
(``train.stop_at_step`` = the pretrain length; reused when the folder already holds it), renders the
lens evidence as the trainer would (:func:`dofnerf.train.lens_search.lens_evidence`; once per patch
count the variants ask for), then runs :func:`dofnerf.dof.estimate.estimate_lenses` once per variant
and compares each
image's estimate with the scene's true lens (:mod:`dofnerf.dof.recovery`): the K ratio estimate / truth,
the focus error as a fraction of the image's disparity range, the in-focus decisions, and the seconds
the estimate took. Prints one line per (scene, variant) and a summary per variant; writes
``<out>/lens_estimation.json``.

Choose estimator defaults on the tuning seeds (``--scenes tuning``) and report them on the evaluation
seeds (``--scenes evaluation``): see docs/scenes.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Optional

import torch

#: Estimator variants: name -> estimate_lenses keyword overrides (plus ``groups``, the lens-groups mode,
#: ``focus_groups``, the focus-sets mode, ``patches``, the evidence's patch count per image in place of
#: ``lens.init_patches``, and ``placement``, the evidence's placement in place of ``lens.init_placement``).
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "full": {"search": "full"},
    "fast": {"search": "fast"},
    "refine_grid": {"refine_grid": True},
    "refine_grid5": {"refine_grid": True, "refine_count": 5},
    "full_grid": {"search": "full", "refine_grid": True},
    "patches4": {"patches": 4},
    "patches8_grid": {"patches": 8, "refine_grid": True},
    "patches12_full": {"patches": 12, "search": "full"},
    "patches12_grid": {"patches": 12, "refine_grid": True},
    "patches12_fast_grid": {"patches": 12, "search": "fast", "refine_grid": True},
    "patches12_full_grid": {"patches": 12, "search": "full", "refine_grid": True},  # the former default
    "mse": {"score": "mse"},
    "tolerance0": {"in_focus_tolerance": 0.0},
    "radius05": {"in_focus_tolerance": 0.0, "in_focus_max_radius_px": 0.5},
    "radius075": {"in_focus_tolerance": 0.0, "in_focus_max_radius_px": 0.75},
    "radius1": {"in_focus_tolerance": 0.0, "in_focus_max_radius_px": 1.0},
    "per_image": {"groups": "image"},
    "no_refine": {"refine": False},
    "field_blur": {"field_blur": "mean"},
    "no_field_blur": {"field_blur": "none"},
    "field_blur1": {"field_blur": "mean", "field_blur_passes": 1},
    "field_blur3": {"field_blur": "mean", "field_blur_passes": 3},
    "no_rule": {"in_focus_max_radius_px": 0.0},
    "field_blur_no_rule": {"field_blur": "mean", "in_focus_max_radius_px": 0.0},
    "focus_per_image": {"focus_groups": "image"},
    "focus_setting": {"focus_groups": "setting"},
    "placement_depth": {"placement": "depth"},
    "placement_grid": {"placement": "grid"},
}


def scene_list(spec: str) -> list[str]:
    """``tuning`` / ``evaluation`` (the procedural family's seed sets) or a comma-separated list."""
    from dofnerf.data.scenes.procedural import EVALUATION_SEEDS, TUNING_SEEDS

    if spec == "tuning":
        return [f"proc-{s}" for s in TUNING_SEEDS]
    if spec == "evaluation":
        return [f"proc-{s}" for s in EVALUATION_SEEDS]
    return [s for s in spec.split(",") if s]


def pretrained_module(scene: str, out: Path, backbone: str, profile: str, overrides: list[str]):
    """(config, scene data, module) of a DoF run of ``scene`` trained up to the switch (cached in ``out``).

    The config is the one composed now (current defaults and ``overrides``), which sets the estimator's
    options; the module is the cached run's, trained with the config of its time."""
    from dofnerf.config import compose
    from dofnerf.runs.load import load_run
    from dofnerf.runs.run import train_run

    base = [f"data.scene={scene}", f"backbone={backbone}", "method=dof", f"profile={profile}",
            f"output_root={out}", "eval.curve_views=0", "trainer.enable_progress_bar=false", *overrides]
    cfg = compose(base)
    pretrain = int(cfg.train.pretrain_steps)
    run_dir = out / "pretrained" / scene
    if not (run_dir / "checkpoints" / "last.ckpt").is_file():
        train_run(compose([*base, f"train.stop_at_step={pretrain}"]), run_dir)
    _stored, scene_data, module = load_run(run_dir)
    return cfg, scene_data, module


def truth_rows(scene_data, estimates: dict, units: str) -> list[dict]:
    """Per-image recovery rows (dataset units) of ``estimates`` against the scene's true lenses."""
    from dofnerf.dof.recovery import image_recovery
    from dofnerf.dof.units import K_to_dataset, disparity_to_dataset
    from dofnerf.runs.evaluate import true_disparity_range

    scale = float(scene_data.scale)
    rows = []
    for index, e in sorted(estimates.items()):
        truth = scene_data.lens_truth[index]
        K = K_to_dataset(e.K, scale) if units == "physical" else e.K
        focus = disparity_to_dataset(e.focus_disparity, scale) if units == "physical" else e.focus_disparity
        row = {"index": int(index), "kind": scene_data.kinds[index], "K": K, "focus_disparity": focus,
               "K_true": truth.K_px_per_disparity, "in_focus": e.in_focus, "group_gain": e.group_gain,
               "group_radius_px": e.group_radius_px}
        row.update(image_recovery(K=K, focus_disparity=focus, K_true=truth.K_px_per_disparity,
                                  focus_disparity_true=truth.focus_disparity,
                                  disparity_range=true_disparity_range(scene_data, index)))
        if truth.K_px_per_disparity:
            row["K_ratio"] = K / truth.K_px_per_disparity
        rows.append(row)
    return rows


def _median(values: list[float]) -> Optional[float]:
    return float(torch.tensor(values, dtype=torch.float64).median()) if values else None


def run_variant(cfg, module, scene_data, evidence: dict, variant: dict[str, Any]) -> dict:
    """Estimate with one variant; its recovery summary, K ratios and seconds.

    ``cfg``: the composed config (its ``lens`` section gives the estimator's defaults); ``evidence``: the
    variant's own (rendered with its ``patches``, see :func:`main`)."""
    from dofnerf.dof.estimate import estimate_lenses, focus_sets_of, lens_groups
    from dofnerf.dof.recovery import recovery_summary

    lens_cfg = cfg["lens"]
    options = dict(variant)
    options.pop("patches", None)
    options.pop("placement", None)
    mode = options.pop("groups", str(lens_cfg["groups"]))
    group_of_image = lens_groups(scene_data.kinds, mode)[0]
    focus_set = focus_sets_of(scene_data.kinds, options.pop("focus_groups", str(lens_cfg["focus_groups"])))
    kwargs = dict(gamma=float(module.cfg.method.gamma),
                  patch_size=int(next(iter(evidence.values())).sharp.shape[1]),
                  in_focus_max_radius_px=float(lens_cfg["init_in_focus_max_radius_px"]),
                  in_focus_tolerance=float(lens_cfg["init_in_focus_tolerance"]),
                  refine=bool(lens_cfg["init_refine"]), search=str(lens_cfg["init_search"]),
                  field_blur=str(lens_cfg["init_field_blur"]))
    kwargs.update(options)
    started = time.perf_counter()
    estimates = estimate_lenses(evidence, {i: group_of_image[i] for i in evidence},
                                focus_sets={i: focus_set[i] for i in evidence}, **kwargs)
    seconds = time.perf_counter() - started
    rows = truth_rows(scene_data, estimates, str(module.cfg.method.units))
    summary = recovery_summary([{**r, "learned_max_radius_px": r.get("learned_max_radius_px", 0.0)} for r in rows])
    ratios = [r["K_ratio"] for r in rows if r.get("K_ratio") is not None
              and r.get("true_max_radius_px", 0.0) > 1.0]
    return {"seconds": seconds, "K_ratio_median": _median(ratios), "summary": summary, "images": rows}


def s_gain(result: dict) -> float:
    """The smallest group gain of a variant's result (the group nearest to being judged in focus)."""
    return min(r["group_gain"] for r in result["images"])


def s_radius(result: dict) -> float:
    """The smallest median group radius (px) of a variant's result, before the in-focus decision."""
    return min(r["group_radius_px"] for r in result["images"])


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", default="tuning")
    parser.add_argument("--backbone", default="grid")
    parser.add_argument("--profile", default="cpu")
    parser.add_argument("--out", default="runs/benchmarks/lens_estimation")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--threads", type=int, default=2)
    args, overrides = parser.parse_known_args(argv)
    overrides = [o for o in overrides if o != "--"]
    unknown = [v for v in args.variants.split(",") if v not in VARIANTS]
    if unknown:
        print(f"error: unknown variant(s) {', '.join(unknown)}; known: {', '.join(VARIANTS)}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    from dofnerf.train.lens_search import lens_evidence

    out = Path(args.out)
    results: dict[str, dict] = {}
    for scene in scene_list(args.scenes):
        print(f"== {scene}: pretraining {args.backbone} to the switch (reused when cached)", flush=True)
        cfg, scene_data, module = pretrained_module(scene, out, args.backbone, args.profile,
                                                     [*overrides, f"threads={args.threads}"])
        if scene_data.lens_truth is None:
            print(f"{scene}: no ground-truth lenses; skipped", file=sys.stderr)
            continue
        P = min(int(module.cfg.train.patch_size), scene_data.height, scene_data.width)
        # (patch count, placement) -> (evidence, render seconds)
        evidence_of: dict[tuple[int, str], tuple[dict, float]] = {}
        results[scene] = {"evidence_seconds": {}, "variants": {}}
        for name in args.variants.split(","):
            patches = int(VARIANTS[name].get("patches", cfg["lens"]["init_patches"]))
            placement = str(VARIANTS[name].get("placement", cfg["lens"]["init_placement"]))
            key = (patches, placement)
            if key not in evidence_of:
                started = time.perf_counter()
                evidence_of[key] = (lens_evidence(module, scene_data, P, patches, placement=placement),
                                    time.perf_counter() - started)
                label = str(patches) if placement == "grid" else f"{patches}-{placement}"
                results[scene]["evidence_seconds"][label] = evidence_of[key][1]
            evidence, render_seconds = evidence_of[key]
            r = run_variant(cfg, module, scene_data, evidence, VARIANTS[name])
            results[scene]["variants"][name] = r
            s = r["summary"]
            ratio = "n/a" if r["K_ratio_median"] is None else f"{r['K_ratio_median']:.2f}"
            focus = "n/a" if s["focus_error_fraction_max"] is None else f"{s['focus_error_fraction_max']:.3f}"
            print(f"{scene:10s} {name:12s} K est/true {ratio:>5s}  focus err max {focus:>6s}  "
                  f"shallow->in focus {s['shallow_taken_in_focus']}/{s['shallow_images']}  "
                  f"sharp->blurred {s['in_focus_given_blur']}/{s['all_in_focus_images']}  "
                  f"evidence {render_seconds:.1f} s + estimate {r['seconds']:.1f} s; group gain "
                  f"{s_gain(r):.4f}, group radius {s_radius(r):.2f} px", flush=True)
        out.mkdir(parents=True, exist_ok=True)  # after every scene, so an interrupted bench keeps its results
        (out / "lens_estimation.json").write_text(json.dumps(results, indent=1, default=float))
    print("\nsummary per variant (over scenes): median K est/true, worst focus error, wrong in-focus decisions")
    for name in args.variants.split(","):
        per = [results[s]["variants"][name] for s in results]
        ratios = [p["K_ratio_median"] for p in per if p["K_ratio_median"] is not None]
        focus = [p["summary"]["focus_error_fraction_max"] for p in per
                 if p["summary"]["focus_error_fraction_max"] is not None]
        wrong = sum(p["summary"]["shallow_taken_in_focus"] + p["summary"]["in_focus_given_blur"] for p in per)
        med = _median(ratios)
        print(f"{name:12s} K est/true {'n/a' if med is None else f'{med:.2f}'}  worst focus err "
              f"{'n/a' if not focus else f'{max(focus):.3f}'}  wrong in-focus decisions {wrong}  "
              f"estimate {sum(p['seconds'] for p in per):.1f} s")
    out.mkdir(parents=True, exist_ok=True)
    (out / "lens_estimation.json").write_text(json.dumps(results, indent=1, default=float))
    print(f"wrote {out / 'lens_estimation.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
