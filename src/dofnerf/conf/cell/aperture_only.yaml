# @package _global_
# Table 6 row "ours, aperture learnable, focus fixed at its initial value".
defaults:
  - override /method: dof
  - override /lens: aperture_only
