# @package backbone
# profile=smoke: seconds.
width: 16
depth: 2
xyz_freqs: 3
n_samples: 12
