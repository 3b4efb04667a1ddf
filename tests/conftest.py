"""Shared fixtures: the symbolic derivation is run once per test session."""
from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Property-based tests: about 200 examples per test in the default run, thousands
# with HYPOTHESIS_PROFILE=slow (see README, "Bad input").
settings.register_profile("default", max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("slow", max_examples=5000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

REPO = Path(__file__).resolve().parents[1]


@functools.lru_cache(maxsize=1)
def _derived():
    from derive.model import derive_model

    return derive_model()


@pytest.fixture(scope="session")
def derived():
    return _derived()


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="module")
def box():
    """The sandbox of the property tests (tests/_properties.py), one per test module."""
    from _properties import Sandbox

    b = Sandbox()
    yield b
    b.remove()
