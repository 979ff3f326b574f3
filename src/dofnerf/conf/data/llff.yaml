# The LLFF layout (one images_<factor>/ folder): the paper's synthetic protocol and all-in-focus inputs.
kind: folder
scene: ???
root: ${oc.env:DOFNERF_DATA,???}
layout: llff
factor: 8            # 4032x3024 / 8 = 504x378, the paper's resolution
holdout: 8
train_mix: f11
ndc: true
sparse_points: none  # DS-NeRF sparse depth: none | colmap (sparse_points.npz from dofnerf-colmap) | groundtruth (from depth/)
