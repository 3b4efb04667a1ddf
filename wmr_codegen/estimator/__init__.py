"""The estimators derived by the toolchain: see filter.py and derive/estimator.py.

The names below load on first use, so that importing a light module of this package
(settings) does not import CasADi.
"""
from __future__ import annotations

_LAZY = {"Estimator": "filter", "Run": "filter", "encoder_sigma": "filter", "fix_covariance": "filter",
         "EstimatorFunctions": "functions", "load_functions": "functions"}
__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
