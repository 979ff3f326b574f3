# dofnerf-render: controllable depth of field from novel viewpoints (supplement Fig. 5).
# Lens values are in the dataset's own units; null = the mean learned value of the training images
# (or, for a baseline run without a lens, K = 0: all in focus).
run_dir: ???
checkpoint: null
out: null             # default: <run_dir>/render
path: test            # test: the test views | spiral: a spiral around the mean pose | train: training views | camera_path
camera_path: null     # path=camera_path: JSON {"poses": [3x4 or 4x4 camera-to-world]} in poses_bounds.npy's frame (spiral writes one)
views: null           # indices into the chosen path (null = all test views; for spiral, `frames` poses)
frames: 30            # spiral frames, and frames per sweep video
video: true           # spiral / camera_path: also path_aif.<video_format> and path_dof.<video_format>
lens_of: null         # a training image index: render with that image's learned lens (K and focus)
focus_at: null        # x,y: focus each view on its pixel (x, y), read from the rendered depth
depth: none           # none | npy (float32, dataset units) | png16 (16-bit, scale in depth_scale.json): raw depth per view
point_cloud: false    # points.ply: coloured points from the rendered depths, in poses_bounds.npy's frame
point_stride: 4       # point cloud: every point_stride-th pixel in x and y
aperture_K: null      # K, pixels of CoC radius per unit inverse depth (dataset units); 0 = all in focus
focus_distance: null  # focus as a distance (dataset units) ...
focus_disparity: null # ... or as an inverse distance (takes precedence)
blades: null          # polygonal bokeh: number of aperture blades (>= 3); null = round
rotation_deg: 0.0     # polygon rotation
gamma: 4.0            # render-time gamma (BokehMe / the authors' render helpers use 4)
sweeps: [focus, aperture]   # videos: a focus sweep and an aperture sweep over the first view
video_format: mp4     # mp4 | gif
device: auto
defaults:
  - _self_
  - override hydra/job_logging: none   # no <job>.log file in the working folder (as dofnerf-scene)
  - override hydra/hydra_logging: none
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
