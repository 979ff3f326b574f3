# Table 6, row "ours (aperture and focus learnable)". Also the default of DoF-NeRF.
learn_aperture: true
learn_focus: true
init: data              # data: per-image grid search at the start of the joint phase | constant
init_K: 0.5             # constant init (paper: 0.5), pixels per unit disparity (physical units)
init_focus_disparity: 0.5
lr: 1.0e-2              # the lens parameters' own learning rate
