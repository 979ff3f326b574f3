"""dofnerf: depth-of-field neural radiance fields (DoF-NeRF) as a config-driven framework."""

__version__ = "0.1.0"
