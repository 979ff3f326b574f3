# dofnerf-scene: write a built-in benchmark scene (physically exact thin-lens renders + ground truth).
#   dofnerf-scene name=cards out=./cards            # the default scene at 128x96, 24 views
#   dofnerf-scene list=true                         # the scenes, one line each
#   dofnerf-scene synthesize=/path/to/llff_scene    # paper's synthetic protocol on a folder with depth/
# Keys, types and defaults: dofnerf.config.schema.SceneAppConfig (`dofnerf-scene --help` lists them).
defaults:
  - base_scene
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
