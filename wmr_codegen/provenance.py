"""What generated an artifact: tool versions and the hash of the inputs, without importing SymPy.

generate.py and every scratch export (SIL, PIL) stamp their files with these, so a
C export made at run time carries the same hash as `wmr-codegen generate` would give.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from importlib import metadata

from wmr_codegen.version import __version__


def tool_versions() -> dict[str, str]:
    """Versions that change the output; Python itself does not."""
    return {"wmr-codegen": __version__, "sympy": metadata.version("sympy"), "casadi": metadata.version("casadi")}


def inputs_hash(params: Mapping[str, float], extra: Mapping[str, object] | None = None) -> str:
    """SHA-256 of the parameters, configuration and tool versions, canonically encoded."""
    payload = {"params": dict(params), "tools": tool_versions(), **(dict(extra or {}))}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
