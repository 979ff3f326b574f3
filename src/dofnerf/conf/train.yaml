# dofnerf-train: the root config. Every swappable part is a config group; see README.md for the
# table -> command map. Override anything on the command line, e.g.
#   dofnerf-train method=nerf profile=smoke data.scene=deep
defaults:
  - _self_
  - data: builtin
  - backbone: nerf
  # lens before method: a method may set lens keys (method=dof_paper sets the released code's lens choices)
  - lens: learn_both
  - method: dof
  - trainer: default
  - logger: tensorboard   # csv | tensorboard (CSV + TensorBoard) | wandb (CSV + TensorBoard + W&B)
  - launcher: sequential
  - profile: cpu
  # per-backbone settings of a profile (sample counts, widths): backbone_profile/<backbone>_<profile>.yaml
  - optional backbone_profile: ${backbone}_${profile}
  - experiment: null

seed: 0
# Where runs go. A run's folder says what it trains: data, scene, method, backbone, lens row, profile and
# seed, then the overrides that the name does not already say (e.g. train.lr=0.001) and h<hash>, the
# first digits of the config hash (every key that changes training changes it). A rerun of a finished
# cell is skipped, an interrupted one resumes, and a folder that holds another configuration is refused
# (force=true overwrites it).
output_root: runs
run_name: ${hydra:runtime.choices.data}-${data.scene}/${hydra:runtime.choices.method}-${hydra:runtime.choices.backbone}-${hydra:runtime.choices.lens}-${hydra:runtime.choices.profile}-s${seed}${dofnerf.run_suffix:}
# resume=true continues from <run_dir>/checkpoints/last.ckpt when its config hash matches; or give a
# checkpoint path (of the same configuration).
resume: true
# Train from scratch in the run folder: overwrites a finished run, a checkpoint or another configuration.
force: false
# A folder of finished runs (searched recursively): a run whose config hash equals one of them is
# copied from it instead of trained (the bench sweeps set it, so cells shared by tables train once).
reuse_from: null
# Hyper-parameter search (lit/objective.py): a list of data.scene values to train this configuration on,
# one after another; the app then returns their mean all-in-focus PSNR (what an Optuna sweep maximises).
search:
  scenes: null
# torch threads (CPU); null = torch's default. Two processes training at once on 2 cores halve both.
threads: null

train:
  steps: ???            # total optimisation steps (both phases)
  pretrain_steps: ???   # phase 1 (random rays, no scatter); the joint phase runs from here to `steps`
  batch_rays: 1024      # rays per phase-1 step
  patch_size: 48        # N_patch: phase-2 patch side in pixels (one patch of one image per step)
  anchor_stride: 16     # N_anchor: distance between patch anchors in pixels
  anchor_mode: topleft  # topleft (released code) | center (paper's wording)
  lr: 5.0e-4            # field learning rate (NeRF: 5e-4)
  joint_lr: 2.0e-4      # field lr at the start of the joint phase (released trainer: 2e-4); null = keep lr
  lr_decay_steps: 250000
  lr_decay_factor: 0.1  # lr * factor ** (step / lr_decay_steps), the counter is not reset at the phase switch
  grad_clip: null
  precision: 32-true
  sparse_batch_rays: 512  # depth-supervised backbones (DS-NeRF): sparse-depth rays per step
  adam_betas: null      # Adam (beta1, beta2) of the backbone's groups; null = the backbone's adam_defaults() or (0.9, 0.999)
  adam_eps: null        # Adam eps of the backbone's groups; null = the backbone's adam_defaults() or 1e-8
  ema_decay: null       # evaluate an exponential moving average of the backbone's parameters with this decay (lit/ema.py); null = off
  group_lr: {}          # per parameter-group learning rates, e.g. train.group_lr.decoder=1e-3 (default: train.lr or the backbone's default_lrs())
  stop_at_step: null    # stop (with a checkpoint) after this step; rerun the same command to resume

eval:
  lpips_net: alex       # alex | vgg; LPIPS is null (with a notice) when the ImageNet weights are not cached
  chunk_rays: 8192
  curve_every: 250      # steps between speed-vs-error points (PSNR on `curve_views` test views)
  curve_views: 1
  preview_every: ${eval.curve_every}

checkpoint:
  every_steps: 500

watchdog:
  enabled: true

hydra:
  run:
    dir: ${output_root}/${run_name}
  sweep:
    dir: ${output_root}/multirun
    subdir: ${run_name}
  job:
    chdir: false
