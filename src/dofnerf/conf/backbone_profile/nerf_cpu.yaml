# @package backbone
# NeRF sized for 2 CPU cores (about 40-50 ms per 512-ray step; see docs/benchmarks.md).
depth: 4
width: 64
n_coarse: 16
n_fine: 16
