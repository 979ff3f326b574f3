# One scene folder given directly: data=path data.root=/path/to/scene (for example dofnerf-colmap's output).
# Keys, types and defaults: dofnerf.config.schema.DataConfig.
defaults:
  - /schema/data/folder@_here_
  - _self_
kind: path
scene: custom        # a name for run folders and reports
root: ???            # the scene folder
layout: llff
train_mix: f11
