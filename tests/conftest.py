"""Shared test hygiene."""

import os
import sys

import pytest

# MuJoCo's offscreen renderer on a machine without a display (as `make test` exports it): a bare `pytest`
# must pick the same backend before any test imports mujoco.
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True, scope="module")
def _no_ray_between_modules():
    """A module that started Ray in-process (through a pipeline command run in the test process) must not
    leave it running for the next module, whose own fixtures start their own instance."""
    yield
    if "ray" in sys.modules:
        import ray

        if ray.is_initialized():
            ray.shutdown()
