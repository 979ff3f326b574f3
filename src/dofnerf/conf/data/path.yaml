# One scene folder given directly: data=path data.root=/path/to/scene (for example dofnerf-colmap's output).
kind: path
scene: custom        # a name for run folders and reports
root: ???
layout: llff         # llff (one images_<factor>/ folder) | triplet (images_<factor>/{f11,f4_obj,f4_bak})
factor: 1
holdout: 8
train_mix: f11
ndc: true
sparse_points: none  # none | colmap (sparse_points.npz from dofnerf-colmap) | groundtruth (needs depth/)
