# dofnerf-train: the root config. Every key, its type and its default are in the schema
# (dofnerf.config.schema.RunConfig; `dofnerf-train --help` lists them with their documentation); this
# file chooses the config groups and names the run folder. Every swappable part is a config group; see
# README.md for the table -> command map. Override anything on the command line, e.g.
#   dofnerf-train method=nerf profile=smoke data.scene=deep
defaults:
  - base_train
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
  # per-data settings of a profile (a built-in scene's size): data_profile/<data>_<profile>.yaml
  - optional data_profile: ${data}_${profile}
  - experiment: null
  - override hydra/help: dofnerf

# A run's folder says what it trains: data, scene, method, backbone, lens row, profile and seed, then
# the overrides that the name does not already say (e.g. train.lr=0.001) and h<hash>, the first digits
# of the config hash (every key that changes training changes it). A rerun of a finished cell is
# skipped, an interrupted one resumes, and a folder that holds another configuration is refused
# (force=true overwrites it).
run_name: ${hydra:runtime.choices.data}-${data.scene}/${hydra:runtime.choices.method}-${hydra:runtime.choices.backbone}-${hydra:runtime.choices.lens}-${hydra:runtime.choices.profile}-s${seed}${dofnerf.run_suffix:}

hydra:
  run:
    dir: ${output_root}/${run_name}
  sweep:
    dir: ${output_root}/multirun
    subdir: ${run_name}
  job:
    chdir: false
