# Table 6, row "focus learnable, aperture fixed at its initial value".
defaults:
  - learn_both
  - _self_
learn_aperture: false
