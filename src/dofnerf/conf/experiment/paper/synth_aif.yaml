# @package _global_
# Table 5: all-in-focus inputs. The original Real Forward-Facing (LLFF) scenes, images_8 (504x378),
# training and evaluation on the all-in-focus images (train_mix f11). For all-in-focus inputs the
# supplement doubles the schedule: N_pretrain = 400k, N_iters = 800k (the NeRF baseline gets the same
# 800k steps). These step counts are set here, after the profile: to shorten a Table 5 run, override
# train.steps / train.pretrain_steps on the command line (profile=... alone does not change them).
#
# Data: <data.root>/<scene>/poses_bounds.npy + images_8/ (the nerf_llff_data layout). data.root comes
#   from $DOFNERF_LLFF, else $DOFNERF_DATA, else the command line. The synthetic DoF dataset's f11
#   folders hold the same images: data=triplet data.train_mix=f11 with that root is equivalent.
# Split: data.holdout = 8 (index % 8 == 0 are test views), as in synth_dof.yaml.
# Method: dofnerf's DoF-NeRF (method=dof, the default); method=dof_paper: the released trainer's choices.
defaults:
  - override /data: llff
  - override /profile: paper
  - _self_

data:
  scene: room
  root: ${oc.env:DOFNERF_LLFF,${oc.env:DOFNERF_DATA,???}}
  layout: llff
  factor: 8
  holdout: 8
  train_mix: f11
  ndc: true

train:
  steps: 800000
  pretrain_steps: 400000
