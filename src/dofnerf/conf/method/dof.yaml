# DoF-NeRF: concentrate (the backbone) then scatter (Algorithm 1) with per-image lens parameters.
# Keys, types and defaults: dofnerf.config.schema.DofMethodConfig.
defaults:
  - base_dof
  - _self_
