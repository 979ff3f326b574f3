# Profile bench uses the cpu sizes.
defaults:
  - dsnerf_cpu
