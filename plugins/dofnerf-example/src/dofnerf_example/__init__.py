"""dofnerf-example: the minimal backbone plugin of docs/plugins.md (``backbone=example``)."""
