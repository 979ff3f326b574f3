"""Hydra config package of the dsnerf plugin: backbone/dsnerf.yaml and backbone_profile/dsnerf_<profile>.yaml."""
