# dofnerf-render: controllable depth of field from novel viewpoints (supplement Fig. 5).
# Lens values are in the dataset's own units; null = the mean learned value of the training images
# (or, for a baseline run without a lens, K = 0: all in focus).
run_dir: ???
checkpoint: null
out: null             # default: <run_dir>/render
path: test            # test: the test views | spiral: a spiral around the mean pose | train: training views
views: null           # indices into the chosen path (null = all test views; for spiral, `frames` poses)
frames: 30            # spiral frames, and frames per sweep video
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
