# Table 6, row "ours (aperture and focus learnable)". Also the default of DoF-NeRF.
learn_aperture: true
learn_focus: true
init: data              # data: grid search on the pretrained field at the start of the joint phase | constant
groups: auto            # images that share one K: aperture (f4_obj + f4_bak, f11 apart) | image (one K per image, the paper) | all | auto (aperture when the layout says it, else image)
init_in_focus_tolerance: 0.02  # data init: K = 0 when the unblurred field's MSE is within this (relative) of the best blur; 0 = off
init_in_focus_max_radius_px: 0.0  # data init: also K = 0 when the best blur's largest radius over the probed patches is below this (px); 0 = off
init_refine: true       # data init: a second, finer K ladder around the first pass's best
init_patches: 12        # data init: patches per image (train.patch_size, on a grid over the image)
init_K: 0.5             # constant init (paper: 0.5), pixels per unit disparity (physical units)
init_focus_disparity: 0.5
lr: 1.0e-2              # the lens parameters' own learning rate
aperture_param: log     # log: K = e^raw (steps relative to K, any scene scale) | softplus: K = log(1 + e^raw)
