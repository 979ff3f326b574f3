# The paper's NeRF backbone (Mildenhall et al. 2020 as used by DoF-NeRF): 8 x 256 MLP with a skip at
# layer 4, 10 / 4 positional-encoding frequencies, 64 coarse + 64 fine samples. The framework adds
# scene_info at instantiate time. Only constructor arguments live here.
_target_: dofnerf.backbones.nerf.model.NeRFBackbone
depth: 8
width: 256
skip: 4
xyz_freqs: 10
dir_freqs: 4
n_coarse: 64
n_fine: 64
density_activation: relu
raw_noise_std: 1.0     # Gaussian noise on the raw density while training (NeRF and DoF-NeRF LLFF configs: 1); 0 = off
use_viewdirs: true
lindisp: false
perturb: true
chunk: 32768
