# @package _global_
# SLURM clusters: many single-GPU jobs (hydra-submitit-launcher). See docs/cluster.md.
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    timeout_min: 720
    gpus_per_node: 1
    tasks_per_node: 1
    cpus_per_task: 8
    mem_gb: 32
    nodes: 1
    partition: null
    array_parallelism: 64
