# One small MLP field sampled uniformly along each ray, plus a learned background colour.
_target_: dofnerf_example.model.TinyFieldBackbone
width: 64
depth: 3
xyz_freqs: 6
n_samples: 48
