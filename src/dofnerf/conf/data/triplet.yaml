# The DoF-NeRF real-world layout: <root>/<scene>/poses_bounds.npy + images_<factor>/{f4_bak,f4_obj,f11}.
# Keys, types and defaults: dofnerf.config.schema.DataConfig.
defaults:
  - /schema/data/folder@_here_
  - _self_
kind: folder
root: ${oc.env:DOFNERF_DATA,???}
factor: 8            # 3976x2652 / 8 = 497x331, the paper's training resolution
