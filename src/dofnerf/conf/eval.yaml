# dofnerf-eval: re-score a finished run's test views (all-in-focus, no scatter).
run_dir: ???
checkpoint: null      # default: <run_dir>/checkpoints/last.ckpt
lpips_net: null       # default: the run's eval.lpips_net
device: auto
defaults:
  - _self_
  - override hydra/job_logging: none   # no <job>.log file in the working folder (as dofnerf-scene)
  - override hydra/hydra_logging: none
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
