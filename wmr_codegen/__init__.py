"""wmr-codegen: verified models, controllers and C code for a slipping WMR.

Public API: `Model` (the derived plant of (1)-(5)).
"""
from __future__ import annotations

__version__ = "0.1.0"

from wmr_codegen.model import Model

__all__ = ["Model", "__version__"]
