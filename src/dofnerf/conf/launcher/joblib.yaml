# @package _global_
# Parallel runs on one machine (hydra-joblib-launcher). Each run gets cpu_count / n_jobs threads.
defaults:
  - override /hydra/launcher: joblib
hydra:
  launcher:
    n_jobs: 2
threads: 1
