"""Config package of the example plugin (Hydra finds backbone/example.yaml here)."""
