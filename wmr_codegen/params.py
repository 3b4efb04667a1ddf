"""The WMR parameter table (Table 1) as a validated TOML file."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

from wmr_codegen.tomlio import check_keys, number, read_toml

# The keys are the paper's symbols, in Table 1's order.
PARAMETER_KEYS: tuple[str, ...] = ("m_c", "I_c", "a", "c", "m_w", "I_w", "I_D", "b", "r")
# G may sit behind the axle (a < 0) or on it; everything else is a positive size.
_SIGNED = {"a"}


def default_params_path() -> Path:
    """The packaged Table 1 file."""
    return Path(str(resources.files("wmr_codegen") / "data" / "table1.toml"))


def load_params(path: str | Path | None = None) -> dict[str, float]:
    """Read and validate a parameter file; None means the packaged Table 1.

    Raises InputError naming the file, the key and the reason for an unknown
    or missing key, a value that is not a number, not finite, or not positive.
    """
    p = default_params_path() if path is None else Path(path)
    table = read_toml(p)
    check_keys(table, PARAMETER_KEYS, str(p), required=PARAMETER_KEYS)
    return {
        key: number(table[key], str(p), key, positive=key not in _SIGNED)
        for key in PARAMETER_KEYS
    }
