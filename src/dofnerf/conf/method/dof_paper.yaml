# @package _global_
# DoF-NeRF as the authors' released trainer runs it, beside dofnerf's defaults (method=dof) in the same
# tables: relu positivity of K and focus (relu(x) + 1e-5, can die at 0), the constant initialisation
# (raw 0.5 for both, K x 10: K = 5, focus 0.5 in the trainer's legacy units), legacy units
# (disparity (1 / t_ndc) / 5), one K per image, and every joint step on a patch (also for an image whose
# lens does not blur, and no in-focus scatter skip). Table 6's lens rows combine with it
# (lens=aperture_only etc.); a frozen parameter then keeps the released constant.
# Keys, types and defaults: dofnerf.config.schema.DofMethodConfig (method) and LensConfig (lens).
defaults:
  - /schema/method/dof@method
  - _self_

method:
  name: dof_paper
  dof: true
  gamma: 2.0
  units: legacy
  scatter_coarse: true
  in_focus_radius_px: 0.0
  in_focus_images_as_rays: false
  in_focus_patch_every: 0
lens:
  init: constant
  init_K: 5.0
  init_focus_disparity: 0.5
  groups: image
  focus_groups: image
  aperture_param: relu
  focus_param: relu
  fixed_at: released
  optimizer: adam
