# The baseline: the backbone alone, trained on random rays for all steps (no scatter, no lens).
# Keys, types and defaults: dofnerf.config.schema.NerfMethodConfig.
defaults:
  - /schema/method/nerf@_here_
  - _self_
