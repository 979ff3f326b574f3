# @package backbone
# NeRF sized for 2 CPU cores.
depth: 4
width: 64
n_coarse: 32
n_fine: 32
