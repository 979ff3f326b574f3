# dofnerf-render: controllable depth of field from novel viewpoints (supplement Fig. 5).
# Lens values are in the dataset's own units; null = the mean learned value of the training images
# (or, for a baseline run without a lens, K = 0: all in focus).
# Keys, types and defaults: dofnerf.config.schema.RenderAppConfig (`dofnerf-render --help` lists them).
defaults:
  - base_render
  - _self_
  - override hydra/job_logging: none   # no <job>.log file in the working folder
  - override hydra/hydra_logging: none
  - override hydra/help: dofnerf
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
