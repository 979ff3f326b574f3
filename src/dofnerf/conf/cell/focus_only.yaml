# @package _global_
# Table 6 row "ours, focus learnable, aperture fixed at its initial value".
defaults:
  - override /method: dof
  - override /lens: focus_only
