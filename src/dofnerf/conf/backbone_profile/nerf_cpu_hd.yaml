# Profile cpu_hd uses the cpu sizes of the NeRF (its schedule is profile=cpu's).
defaults:
  - nerf_cpu
