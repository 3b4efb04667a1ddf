"""Shared fixtures: the symbolic derivation is run once per test session."""
from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Property-based tests: 100 examples per test in the default run (the test time), thousands
# with HYPOTHESIS_PROFILE=slow (see README, "Bad input").
settings.register_profile("default", max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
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


# Ctrl-C stops the test run at once. The command line turns SIGINT into exit status 130, as a
# shell expects, so a test calling `main` in-process would see a failed command and pytest would
# go on to the next test. In-process calls therefore raise KeyboardInterrupt again on 130, except
# in the tests of the signal handling itself (marked `interrupts`), which assert the 130.
_EXPECTING_INTERRUPTS = [False]


def _interruptible(main):
    @functools.wraps(main)
    def wrapper(*args, **kwargs):
        code = main(*args, **kwargs)
        if code == 130 and not _EXPECTING_INTERRUPTS[0]:
            raise KeyboardInterrupt("SIGINT during an in-process wmr-codegen command")
        return code

    return wrapper


def _patch_cli_main() -> None:
    import wmr_codegen.cli as cli_pkg
    import wmr_codegen.cli.app as cli_app

    cli_pkg.main = cli_app.main = _interruptible(cli_app.main)


_patch_cli_main()  # before the test modules import `main`


@pytest.fixture(autouse=True)
def _interrupts_expected(request):
    _EXPECTING_INTERRUPTS[0] = request.node.get_closest_marker("interrupts") is not None
    yield
    _EXPECTING_INTERRUPTS[0] = False
