# dofnerf-eval: re-score a finished run's test views (all-in-focus, no scatter).
# Keys, types and defaults: dofnerf.config.schema.EvalAppConfig (`dofnerf-eval --help` lists them).
defaults:
  - base_eval
  - _self_
  - override hydra/job_logging: none   # no <job>.log file in the working folder
  - override hydra/hydra_logging: none
  - override hydra/help: dofnerf
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
