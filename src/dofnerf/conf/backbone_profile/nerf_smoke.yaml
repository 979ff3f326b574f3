# @package backbone
# A tiny NeRF for tests. Softplus density: with relu, a width-16 fine network can start with zero density
# at every sample and never receive a gradient (a dead field whose PSNR curve stays flat).
depth: 2
width: 16
xyz_freqs: 4
dir_freqs: 2
n_coarse: 8
n_fine: 8
density_activation: softplus
