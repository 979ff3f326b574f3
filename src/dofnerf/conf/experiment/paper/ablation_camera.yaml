# @package _global_
# Table 6, scene "camera" of the real-world dataset (protocol: real_dof.yaml). The ablation row (NeRF,
# aperture only, focus only, both) is the `cell` option group: +cell=nerf|aperture_only|focus_only|both.
defaults:
  - paper/real_dof
  - _self_

data:
  scene: camera
