# @package _global_
# Table 4: the synthetic shallow-DoF protocol (see synth_dof.yaml) on the DS-NeRF backbone (depth
# supervision from COLMAP sparse points; the dofnerf-dsnerf plugin in plugins/dofnerf-dsnerf must be
# installed). Each scene folder also needs sparse_points.npz (dofnerf-colmap writes it).
# Method: dofnerf's DoF-NeRF on the DS-NeRF backbone (method=dof, the default); method=dof_paper: the released trainer's choices.
defaults:
  - paper/synth_dof
  - override /backbone: dsnerf
  - _self_

data:
  sparse_points: colmap   # sparse_points.npz in each scene folder (dofnerf-colmap writes it)
