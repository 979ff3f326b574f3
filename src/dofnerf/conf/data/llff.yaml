# The LLFF layout (one images_<factor>/ folder): the paper's synthetic protocol and all-in-focus inputs.
# Keys, types and defaults: dofnerf.config.schema.DataConfig.
defaults:
  - /schema/data/folder@_here_
  - _self_
kind: folder
root: ${oc.env:DOFNERF_DATA,???}
layout: llff
factor: 8            # 4032x3024 / 8 = 504x378, the paper's resolution
train_mix: f11
