"""Shared pytest fixtures: the Warp devices to test on, and a seeded NumPy generator.

Tests run on the CPU always and on the first CUDA device when one is present. A test asks for
the ``device`` fixture to run once per device, or parametrizes ``device`` itself with
:func:`available_devices` (a direct parametrization overrides the fixture).
"""

import numpy as np
import pytest
import warp as wp

import sphwarp.kernels  # noqa: F401  (sets wp.config: no backward code, quiet log)

wp.init()

#: Seed of every NumPy generator the tests use, so a failure reproduces exactly.
SEED = 20240611


def available_devices() -> list[str]:
    """"cpu", plus "cuda:0" when Warp sees a CUDA device."""
    return ["cpu"] + (["cuda:0"] if wp.get_cuda_device_count() else [])


DEVICES = available_devices()
PRECISIONS = ["float32", "float64"]


@pytest.fixture(params=DEVICES)
def device(request) -> str:
    """Each Warp device in turn."""
    return request.param


@pytest.fixture(params=PRECISIONS)
def precision(request) -> str:
    """Each kernel precision in turn."""
    return request.param


@pytest.fixture(autouse=True)
def seed_numpy():
    """Seed NumPy's global generator before every test (for code that uses np.random.*)."""
    np.random.seed(SEED)
    yield


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh seeded generator per test."""
    return np.random.default_rng(SEED)
