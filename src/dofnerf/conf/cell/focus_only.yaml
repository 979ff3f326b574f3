# @package _global_
# Table 6 row "ours, focus learnable, aperture fixed at its initial value": the paper's initial value,
# the released trainer's constant (lens.fixed_at=released: raw 0.5, converted into physical units), so
# the row measures what learning the aperture adds over a start that knows nothing of the data.
# lens.fixed_at=estimate freezes it at the data-driven estimate instead (docs/experiments.md).
defaults:
  - override /method: dof
  - override /lens: focus_only
lens:
  fixed_at: released
