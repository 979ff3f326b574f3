# @package _global_
# Table 6, scene "camera" of the real-world dataset (protocol: real_dof.yaml). The ablation row (NeRF,
# aperture only, focus only, both) is the `cell` option group: +cell=nerf|aperture_only|focus_only|both.
# Method: dofnerf's DoF-NeRF (the cell rows); a frozen lens parameter is fixed at the released trainer's
# constant, the paper's initial value (the cells set lens.fixed_at=released; lens.fixed_at=estimate: at
# the data-driven estimate).
defaults:
  - paper/real_dof
  - _self_

data:
  scene: camera
