# @package _global_
# Table 6 row "ours, aperture and focus learnable" (DoF-NeRF as in Tables 2-5).
defaults:
  - override /method: dof
  - override /lens: learn_both
