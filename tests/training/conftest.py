"""The tiny SUMO fixtures (`tiny_scenes`, `tiny_samples`) live in tests/conftest.py."""

from tests.conftest import _tiny_config

TINY = _tiny_config()
