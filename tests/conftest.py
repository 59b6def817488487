"""Shared test hygiene."""

import sys

import pytest

from dexray.cluster.cli import prefer_egl_without_display

# a bare `pytest` picks the backend the CLI (and `make test`) would, before any test imports mujoco
prefer_egl_without_display()


@pytest.fixture(autouse=True, scope="module")
def _no_ray_between_modules():
    """A module that started Ray in-process (through a pipeline command run in the test process) must not
    leave it running for the next module, whose own fixtures start their own instance."""
    yield
    if "ray" in sys.modules:
        import ray

        if ray.is_initialized():
            ray.shutdown()
