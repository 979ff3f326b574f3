# @package _global_
# The paper's real-world protocol (Table 2; Table 6 scene "camera"): the DoF-NeRF real dataset,
# 7 scenes (amiya, camera, plant, turtle, kendo, desk, shelf), 20-30 triplets each, 3976x2652 / 8 =
# 497x331, training on shallow-DoF images alternating background-focused (odd index, f4_bak) and
# foreground-focused (even index, f4_obj), evaluation all-in-focus on the held-out f11 images.
#
# Data: <data.root>/<scene>/poses_bounds.npy + images_8/{f4_bak,f4_obj,f11}. data.root comes from
#   $DOFNERF_REAL_DOF, else $DOFNERF_DATA, else the command line (data.root=/path/to/real_dof).
#
# Split: data.holdout = 8, i.e. test views are the images with index % 8 == 0 (the released code's
#   llffhold default). The released configs use 7 and the paper's text says 1/9 of the images; the
#   paper does not say which one produced its numbers. Override with data.holdout=7 or data.holdout=9.
# Method: dofnerf's DoF-NeRF (method=dof, the root config's default: lens groups, data-driven lens
#   estimate, log-parametrised K). method=dof_paper runs the released trainer's choices instead (relu,
#   constant raw 0.5, legacy units, every joint step on a patch); the sweeps can run both side by side.
# Lens: "not learnable" (Table 6's cells) means fixed at the released constant, the paper's initial
#   value (lens.fixed_at=released: raw 0.5, converted into physical units, dof/lens.py:
#   legacy_lens_to_physical); lens.fixed_at=estimate fixes it at the data-driven estimate of the joint
#   phase's start.
defaults:
  - override /data: triplet
  - override /profile: paper
  - _self_

data:
  scene: camera
  root: ${oc.env:DOFNERF_REAL_DOF,${oc.env:DOFNERF_DATA,???}}
  layout: triplet
  factor: 8
  holdout: 8
  train_mix: alternate
  ndc: true
