# The DoF-NeRF real-world layout: <root>/<scene>/poses_bounds.npy + images_<factor>/{f4_bak,f4_obj,f11}.
kind: folder
scene: ???
root: ${oc.env:DOFNERF_DATA,???}
layout: triplet
factor: 8            # 3976x2652 / 8 = 497x331, the paper's training resolution
holdout: 8
train_mix: alternate
ndc: true
sparse_points: none  # DS-NeRF sparse depth: none | colmap (sparse_points.npz from dofnerf-colmap) | groundtruth (from depth/)
