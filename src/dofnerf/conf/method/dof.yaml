# DoF-NeRF: concentrate (the backbone) then scatter (Algorithm 1) with per-image lens parameters.
# Keys, types and defaults: dofnerf.config.schema.DofMethodConfig.
defaults:
  - /schema/method/dof@_here_
  - _self_
