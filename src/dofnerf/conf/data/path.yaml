# One scene folder given directly: data=path data.root=/path/to/scene (for example dofnerf-colmap's output).
# Keys, types and defaults: dofnerf.config.schema.PathDataConfig.
defaults:
  - /schema/data/path@_here_
  - _self_
kind: path
scene: custom        # a name for run folders and reports
root: null           # required: the scene folder (poses_bounds.npy + images/)
layout: llff
train_mix: f11
factor: auto         # auto: the smallest integer downsampling whose decoded images fit max_image_memory_mb; or an int
# Sharp references for the held-out views (llff layout). Shallow-DoF photos have none: then the plain
# all-in-focus score compares a sharp render with a blurred photo, and metrics.json says so and adds a
# refocused score (the render blurred by a lens fitted to each held-out photo, the field frozen).
photos_sharp: false  # true when the photos themselves are all-in-focus (small aperture)
