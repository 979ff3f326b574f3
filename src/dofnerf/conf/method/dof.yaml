# DoF-NeRF: concentrate (the backbone) then scatter (Algorithm 1) with per-image lens parameters.
name: dof
dof: true
gamma: 2.0              # released trainer: 2; render helpers / BokehMe: 4
units: physical         # physical: metric inverse depth | legacy: released trainer's (1/t_ndc)/5 and K x 10
scatter_coarse: true    # also scatter the coarse output (with the fine disparity), as the authors do
in_focus_radius_px: 0.05  # skip the scatter for a patch whose largest |radius| is below this
