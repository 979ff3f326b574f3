# Table 6, row "ours (aperture and focus learnable)". Also the default of DoF-NeRF.
learn_aperture: true
learn_focus: true
init: data              # data: grid search on the pretrained field at the start of the joint phase | constant | truth (the scene's ground-truth lenses: an oracle, built-in scenes)
groups: auto            # images that share one K: aperture (f4_obj + f4_bak, f11 apart) | image (one K per image, the paper) | all | auto (aperture when the layout says it, else image)
init_in_focus_tolerance: 0.0  # data init: K = 0 when the group's best blur improves its relative MSE by less than this; 0 = off (chosen on the tuning seeds: docs/method.md)
init_in_focus_max_radius_px: 0.5  # data init: K = 0 when the group's median largest radius at its best blur is below this (px); 0 = off
init_refine: true       # data init: a second, finer K ladder around the first pass's best
init_K_scale: 1.0       # data init: the learned K starts at this multiple of the estimate (a field pretrained on captures of different focus averages them, so the estimate is low)
init_search: full       # data init: full (every image scores every K rung) | fast (6 images per group climb the K ladder and stop past the best; the others get their focus at the group's K)
init_patches: 12        # data init: patches per image (train.patch_size, on a grid over the image)
init_K: null            # constant initial K (method.units); null: the released trainer's (raw 0.5, x10 in legacy units: K = 5; in physical units the K that blurs like it near its focus, dof/lens.py)
init_focus_disparity: null  # constant initial focus disparity; null: the released trainer's (0.5 legacy, 0.6 / ndc_near physical)
fixed_at: estimate      # a frozen parameter (Table 6 rows aperture_only / focus_only) is fixed at: estimate (the data-driven estimate of the joint phase's start) | released (the released trainer's constant)
focus_param: softplus   # focus positivity: softplus | relu (the released code's relu(x) + 1e-5)
lr: 1.0e-2              # the lens parameters' own learning rate
optimizer: lazy_adam    # lazy_adam: an image's lens entries move only on the steps that draw it (dof/lazy_adam.py) | adam: plain Adam (the released trainer)
aperture_param: log     # log: K = e^raw (steps relative to K, any scene scale) | softplus: K = log(1 + e^raw) | relu (the released code's relu(x) + 1e-5)
