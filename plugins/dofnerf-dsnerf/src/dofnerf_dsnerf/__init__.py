"""dofnerf-dsnerf: DS-NeRF's depth supervision on dofnerf's NeRF backbone (``backbone=dsnerf``).

The class lives in :mod:`dofnerf_dsnerf.model`; importing this package imports nothing else.
"""

__version__ = "0.1.0"
