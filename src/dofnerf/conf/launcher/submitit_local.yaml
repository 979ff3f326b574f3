# @package _global_
# The submitit launcher's local executor (hydra-submitit-launcher): every cell of a sweep is a submitit
# job started as a process on this machine, through the same submission, pickling, waiting and result
# code path as launcher=submitit on SLURM. For checking a sweep before sending it to a cluster, and for
# one machine without SLURM. All cells start at once: one torch thread each (threads=1), so keep the
# sweep's cell count near the core count. Logs: <sweep dir>/.submitit/<job id>/. See docs/cluster.md.
defaults:
  - override /hydra/launcher: submitit_local
hydra:
  launcher:
    timeout_min: 60
    cpus_per_task: 1
    gpus_per_node: 0
    tasks_per_node: 1
    nodes: 1
threads: 1
