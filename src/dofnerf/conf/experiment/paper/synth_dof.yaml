# @package _global_
# The paper's synthetic shallow-DoF protocol (Tables 3, 4, 6 scene "room"): the 8 Real Forward-Facing
# scenes (fortress, leaves, room, trex, fern, flower, horns, orchids); the original images are the
# all-in-focus f11, the shallow-DoF pair was rendered with DPT disparity + BokehMe (blur 20, focus
# 0.1 / 0.9). 4032x3024 / 8 = 504x378. Training alternates f4_bak (odd) / f4_obj (even); evaluation
# all-in-focus on the held-out f11 images.
#
# Data: <data.root>/<scene>/poses_bounds.npy + images_8/{f4_bak,f4_obj,f11}. data.root comes from
#   $DOFNERF_SYNTH_DOF, else $DOFNERF_DATA, else the command line (data.root=/path/to/synth_dof).
# Split: data.holdout = 8 (index % 8 == 0 are test views; the LLFF convention and the released code's
#   default; released configs: 7, paper text: 1/9). Override with data.holdout=7 or 9.
# Method: dofnerf's DoF-NeRF (method=dof, the default); method=dof_paper: the released trainer's choices.
defaults:
  - override /data: triplet
  - override /profile: paper
  - _self_

data:
  scene: room
  root: ${oc.env:DOFNERF_SYNTH_DOF,${oc.env:DOFNERF_DATA,???}}
  layout: triplet
  factor: 8
  holdout: 8
  train_mix: alternate
  ndc: true
