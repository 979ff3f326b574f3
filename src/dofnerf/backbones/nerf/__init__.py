"""Built-in NeRF backbone (the paper's coarse + fine NeRF); config in ``conf/backbone/nerf.yaml``."""
