# @package backbone
depth: 2
width: 16
xyz_freqs: 4
dir_freqs: 2
n_coarse: 8
n_fine: 8
