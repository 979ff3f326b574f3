# One scene folder given directly: data=path data.root=/path/to/scene (for example dofnerf-colmap's output).
kind: path
scene: custom        # a name for run folders and reports
root: null           # required: the scene folder (poses_bounds.npy + images/)
layout: llff         # llff (one images_<factor>/ folder) | triplet (images_<factor>/{f11,f4_obj,f4_bak})
factor: auto         # auto: the smallest integer downsampling whose decoded images fit max_image_memory_mb; or an int
max_image_memory_mb: 2048  # memory budget (MiB) of the decoded float32 images (every image set the loader holds)
holdout: 8
train_mix: f11
ndc: true
sparse_points: none  # none | colmap (sparse_points.npz from dofnerf-colmap) | groundtruth (needs depth/)
# Sharp references for the held-out views (llff layout). Shallow-DoF photos have none: then the plain
# all-in-focus score compares a sharp render with a blurred photo, and metrics.json says so and adds a
# refocused score (the render blurred by a lens fitted to each held-out photo, the field frozen).
photos_sharp: false  # true when the photos themselves are all-in-focus (small aperture)
aif_folder: null     # a folder (relative to root, or absolute) of all-in-focus photos, one per pose
sharp_every: null    # k: every k-th photo (index % k == 0) is sharp and held out (Deblur-NeRF's split; sets holdout)
