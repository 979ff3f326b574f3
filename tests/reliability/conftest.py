from tests.integration.conftest import _scene_cache  # noqa: F401  (same temporary scene cache)
