# A built-in benchmark scene (generated on first use into the cache; see `dofnerf-scene list=true`).
kind: builtin
scene: cards
width: 128
height: 96
num_views: 24
scene_seed: 0
root: null           # not used for built-in scenes
layout: triplet
factor: 1
holdout: 8
train_mix: alternate # alternate (f4_bak odd / f4_obj even) | f4_obj | f4_bak | f11
ndc: true
sparse_points: none  # DS-NeRF sparse depth: none | colmap (sparse_points.npz from dofnerf-colmap) | groundtruth (from depth/)
