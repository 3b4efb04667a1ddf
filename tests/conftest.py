"""Shared fixtures: the symbolic derivation is run once per test session."""
from __future__ import annotations

import functools
from pathlib import Path

import pytest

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
