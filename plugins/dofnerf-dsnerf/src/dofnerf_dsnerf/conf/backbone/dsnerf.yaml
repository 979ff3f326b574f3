# DS-NeRF (Deng et al. CVPR 2022): the NeRF backbone (backbone/nerf.yaml, inherited) plus a depth loss
# on sparse points: the released code's weighted MSE (its LLFF setting) or the paper's ray-termination
# (KL) loss. Needs data.sparse_points=colmap|groundtruth.
defaults:
  - nerf
  - _self_
_target_: dofnerf_dsnerf.model.DSNeRFBackbone
depth_loss: mse        # mse (released LLFF configs: depth_loss) | kl (the paper's Eq. 8-9, released: sigma_loss)
depth_lambda: 0.1      # DS-NeRF's depth_lambda (released LLFF configs: the weight of the MSE depth loss)
coarse_lambda: null    # the same loss on the coarse weights; null = depth_lambda, 0 = fine only
sigma: 0.02            # (kl only) Gaussian width at the mean reprojection error, ray-parameter units (NDC t)
max_depth_rays: null   # at most this many sparse-depth rays per step; null = all the data layer gives
