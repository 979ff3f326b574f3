# @package _global_
# Table 6 row "NeRF": the backbone alone (no scatter, no lens parameters).
defaults:
  - override /method: nerf
