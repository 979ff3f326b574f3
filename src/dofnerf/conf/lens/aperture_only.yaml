# Table 6, row "aperture learnable, focus fixed at its initial value".
defaults:
  - learn_both
  - _self_
learn_focus: false
