# DoF-NeRF: concentrate (the backbone) then scatter (Algorithm 1) with per-image lens parameters.
name: dof
dof: true
gamma: 2.0              # released trainer: 2; render helpers / BokehMe: 4
units: physical         # physical: metric inverse depth | legacy: released trainer's (1/t_ndc)/5 and K x 10
scatter_coarse: true    # also scatter the coarse output (with the fine disparity), as the authors do
in_focus_radius_px: 0.05  # skip the scatter for a patch whose largest |radius| is below this
# joint phase: a step whose drawn image is in focus (K |d - d_F| < in_focus_radius_px over the whole
# disparity range) trains the field on random rays of the in-focus images instead of the patch (false:
# always the patch, as the paper); on every in_focus_patch_every-th joint step the patch also gives
# that image's lens (only, field detached) a gradient, so it can leave focus (0: never)
in_focus_images_as_rays: true
in_focus_patch_every: 8
