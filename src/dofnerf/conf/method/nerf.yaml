# The baseline: the backbone alone, trained on random rays for all steps (no scatter, no lens).
name: nerf
dof: false
