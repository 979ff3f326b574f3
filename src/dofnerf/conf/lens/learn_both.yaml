# Table 6, row "ours (aperture and focus learnable)". Also the default of DoF-NeRF.
# Keys, types and defaults: dofnerf.config.schema.LensConfig (this row changes none of them).
