"""wmr-codegen: verified models, controllers and C code for a slipping WMR.

Public API: `Model` (the derived plant of (1)-(5)), `simulate` (one closed loop,
the Python twin of `wmr-codegen simulate`) and `sweep` (a Monte Carlo sweep,
the twin of `wmr-codegen sweep`, returning a pandas DataFrame).
"""
from __future__ import annotations

from wmr_codegen.model import Model
from wmr_codegen.version import __version__


def simulate(*args, **kwargs):
    """One closed loop on the compiled parametric loop; see wmr_codegen.sim.api.simulate."""
    from wmr_codegen.sim.api import simulate as _simulate

    return _simulate(*args, **kwargs)


def sweep(*args, **kwargs):
    """A sweep; returns its results table. See wmr_codegen.sim.sweep.sweep."""
    from wmr_codegen.sim.sweep import sweep as _sweep

    return _sweep(*args, **kwargs)


__all__ = ["Model", "simulate", "sweep", "__version__"]
