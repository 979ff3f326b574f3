# @package _global_
# Example hyper-parameter search (Optuna, optional extra: pip install "dofnerf[search]"): the lens learning
# rate and the in-focus rule of the lens estimation, scored by DoF-NeRF's mean all-in-focus PSNR over
# the TUNING scenes of the generalisation suite (never the evaluation scenes), grid backbone.
#   dofnerf-train +sweep=search/lens                                  (24 trials x 3 scenes, profile=cpu)
#   dofnerf-train +sweep=search/lens profile=smoke hydra.sweeper.n_trials=8   (a seconds-per-trial check)
# Optuna writes the best parameters to ${output_root}/sweeps/search/lens/optimization_results.yaml.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe
  - override /data: builtin
  - override /backbone: grid
  - override /method: dof
  - override /profile: cpu
  - _self_

search:
  scenes: [proc-0, proc-2, proc-5]   # tuning seeds only (data/scenes/procedural.py: TUNING_SEEDS)

hydra:
  mode: MULTIRUN
  sweep:
    dir: ${output_root}/sweeps/search/lens
  sweeper:
    direction: maximize
    study_name: lens
    storage: null
    n_trials: 24
    n_jobs: 1
    sampler:
      seed: 0
    params:
      lens.lr: tag(log, interval(0.005, 0.2))
      lens.init_in_focus_max_radius_px: interval(0.25, 2.0)
