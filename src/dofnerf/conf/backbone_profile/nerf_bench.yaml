# Profile bench uses the cpu sizes.
defaults:
  - nerf_cpu
