# dofnerf-eval: re-score a finished run's test views (all-in-focus, no scatter).
run_dir: ???
checkpoint: null      # default: <run_dir>/checkpoints/last.ckpt
lpips_net: null       # default: the run's eval.lpips_net
device: auto
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
