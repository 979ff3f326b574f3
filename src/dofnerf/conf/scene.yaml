# dofnerf-scene: write a built-in benchmark scene (physically exact thin-lens renders + ground truth).
#   dofnerf-scene name=cards out=./cards            # the default scene at 128x96, 24 views
#   dofnerf-scene list=true                         # the scenes, one line each
#   dofnerf-scene synthesize=/path/to/llff_scene    # paper's synthetic protocol on a folder with depth/
defaults:
  - _self_
  - override hydra/job_logging: none   # no <job>.log file in the working folder
  - override hydra/hydra_logging: none

name: cards           # cards | floor | deep | highlights | flat | hard
out: null             # output folder (required unless list=true or synthesize=...)
list: false
width: 128
height: 96
views: 24
seed: 0
lens_samples: null    # rays per out-of-focus pixel; null = the scene's default (256; highlights 400, hard 1024)
aa_samples: null      # rays per pixel of the all-in-focus images; null = the scene's (64; hard 256)
factor: null          # also write images_<factor>/ (box-averaged)
overwrite: false      # replace the generated files in a non-empty out (other files are kept)
protocol: thinlens    # thinlens (exact Monte-Carlo) | synthetic (f4 images from f11 + depth, BokehMe-style)
synthesize: null      # a scene folder with images (images/f11/ or images/) and depth/: add f4_bak / f4_obj
blur_parameter: 20.0  # synthetic protocol: CoC radius (px) at full normalised disparity
gamma: 4.0            # synthetic protocol: scatter gamma (BokehMe)
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
