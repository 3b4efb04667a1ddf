"""The WMR parameter table (Table 1) as a validated TOML file."""
from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from importlib import resources
from pathlib import Path

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.tomlio import MAX_MAGNITUDE, MIN_MAGNITUDE, check_keys, number, read_toml  # noqa: F401 (the magnitudes are part of this module's API)

# The keys are the paper's symbols, in Table 1's order.
PARAMETER_KEYS: tuple[str, ...] = ("m_c", "I_c", "a", "c", "m_w", "I_w", "I_D", "b", "r")
# What each key measures, for the errors (a new user had to guess that b is half the track and
# that the mass splits into the platform and the two wheels).
MEANING: dict[str, str] = {
    "m_c": "kg, the mass of the platform: the whole robot less its two driving wheels",
    "I_c": "kg m^2, the platform's inertia about the vertical axis through its centre of mass G",
    "a": "m, how far G lies ahead of the axle midpoint M (negative: behind it)",
    "c": "m, how far the tracked point P lies ahead of M",
    "m_w": "kg, the mass of one driving wheel (with what turns with it)",
    "I_w": "kg m^2, one wheel's inertia about its axle",
    "I_D": "kg m^2, one wheel's inertia about a diameter (the vertical axis)",
    "b": "m, half the track: from M to each wheel's contact point",
    "r": "m, the wheel radius",
}
# G may sit behind the axle (a < 0) or on it; everything else is a positive size.
_SIGNED = {"a"}
# The magnitudes a table may hold: tomlio.MIN_MAGNITUDE, MAX_MAGNITUDE (imported above).
# M of (5) is inverted by every step of the plant. Above this condition number
# its smaller eigenvalue keeps fewer than 4 significant digits in double. With a payload
# (wmr_codegen.unmodeled) the matrix the plant integrates is M + dM, and the limit is on that.
MAX_CONDITION = 1e12
# The payload's keys of the robot table, in the order of the payload vector of derive/
# (payload_M(params, [m_p, I_p, d_x, d_y])).
PAYLOAD_KEYS: tuple[str, ...] = ("payload_mass", "payload_inertia", "payload_dx", "payload_dy")


def default_params_path() -> Path:
    """The packaged Table 1 file."""
    return Path(str(resources.files("wmr_codegen") / "data" / "table1.toml"))


def load_params(path: str | Path | None = None) -> dict[str, float]:
    """Read and validate a parameter file; None means the packaged Table 1.

    Raises InputError naming the file, the key and the reason for an unknown
    or missing key, a value that is not a number, not finite, not positive, or
    whose magnitude lies outside [MIN_MAGNITUDE, MAX_MAGNITUDE].
    """
    p = default_params_path() if path is None else Path(path)
    return validate_params(read_toml(p), str(p))


def validate_params(table: Mapping[str, object], source: str) -> dict[str, float]:
    """The checks of load_params on a table already in memory (a TOML file's or a Python dict).

    The optional plant keys of wmr_codegen.unmodeled (friction, payload, motor) are allowed and
    checked, but not returned: they never enter the derivation (see load_unmodeled), and so are
    the robot's ratings (wmr_codegen.ratings: top speed, torque limit; see load_ratings).
    An error on a Table 1 key says what the key measures."""
    from wmr_codegen.ratings import KEYS as RATINGS, validate_ratings
    from wmr_codegen.unmodeled import KEYS as OPTIONAL, validate_unmodeled

    check_keys(table, PARAMETER_KEYS + RATINGS + OPTIONAL, source)
    for key in PARAMETER_KEYS:
        if key not in table:
            raise InputError(source, key, f"missing ({MEANING[key]})")
    validate_ratings(table, source)
    validate_unmodeled(table, source)
    out = {}
    for key in PARAMETER_KEYS:
        try:
            x = number(table[key], source, key, positive=key not in _SIGNED, bound=MAX_MAGNITUDE)
            if x != 0 and abs(x) < MIN_MAGNITUDE:
                raise InputError(source, key, f"must be at least {MIN_MAGNITUDE:g} in magnitude (got {table[key]!r})")
        except InputError as exc:
            raise InputError(source, key, f"{exc.reason} ({MEANING[key]})") from None
        out[key] = x
    return out


def load_ratings(path: str | Path | None = None) -> dict[str, float]:
    """The robot's ratings (wmr_codegen.ratings) of a parameter file, checked; {} when it has none."""
    from wmr_codegen.ratings import validate_ratings

    p = default_params_path() if path is None else Path(path)
    table = read_toml(p)
    validate_params(table, str(p))
    return validate_ratings(table, str(p))


def load_unmodeled(path: str | Path | None = None) -> dict[str, float]:
    """The optional plant keys (wmr_codegen.unmodeled) of a parameter file, checked; {} when it has none."""
    from wmr_codegen.unmodeled import validate_unmodeled

    p = default_params_path() if path is None else Path(path)
    table = read_toml(p)
    validate_params(table, str(p))
    return validate_unmodeled(table, str(p))


@functools.lru_cache(maxsize=1)
def _table1() -> tuple[tuple[str, float], ...]:
    return tuple(load_params().items())


def inertia_problem(M: np.ndarray | None) -> str | None:
    """What is wrong with M of (5) as a matrix to invert in double, or None.

    Property 1 needs M symmetric positive definite; in floating point we also
    need it finite and its condition number at most MAX_CONDITION.
    """
    if M is None or not np.all(np.isfinite(M)):
        return "overflows a double"
    with np.errstate(all="ignore"):
        eig = np.linalg.eigvalsh((M + M.T) / 2)
    if not np.all(np.isfinite(eig)):
        return "has eigenvalues that overflow a double"
    lo, hi = float(eig[0]), float(eig[-1])
    if not lo > 0:
        return f"is not positive definite in double (eigenvalues {lo:.3g}, {hi:.3g})"
    if hi / lo > MAX_CONDITION:
        return f"has condition number {hi / lo:.3g}, above the limit of {MAX_CONDITION:g}"
    return None


def _evaluate(inertia_of: Callable[[Mapping[str, float]], np.ndarray], params: Mapping[str, float]) -> np.ndarray | None:
    try:
        with np.errstate(all="ignore"):
            return np.asarray(inertia_of(params), dtype=float)
    except (ArithmeticError, ValueError):
        return None


def _badness(M: np.ndarray | None) -> float:
    """log10 of the condition number of M, inf when M is unusable: lower is better."""
    if M is None or not np.all(np.isfinite(M)):
        return math.inf
    with np.errstate(all="ignore"):
        eig = np.linalg.eigvalsh((M + M.T) / 2)
    if not (np.all(np.isfinite(eig)) and eig[0] > 0):
        return math.inf
    return math.log10(eig[-1] / eig[0])


def check_inertia(
    params: Mapping[str, float], file: str, inertia_of: Callable[[Mapping[str, float]], np.ndarray]
) -> None:
    """After the derivation: M of (5), evaluated in double, must be finite and well conditioned.

    `inertia_of(params)` evaluates M (generate passes the derived M; the tests
    may pass the textbook closed form). On failure the error names the key to
    blame: of the keys whose Table 1 value alone would repair M, the one
    furthest from Table 1 on a log scale; if none would, the one whose Table 1
    value brings the condition number down most.
    """
    problem = inertia_problem(_evaluate(inertia_of, params))
    if problem is None:
        return
    reference = dict(_table1())

    def distance(key: str) -> float:
        x, ref = abs(params[key]), abs(reference[key])
        return abs(math.log10(x / ref)) if x > 0 else 0.0

    def score(key: str) -> tuple[bool, float, float]:
        repaired = _evaluate(inertia_of, {**params, key: reference[key]})
        fixed = inertia_problem(repaired) is None
        return (not fixed, 0.0 if fixed else _badness(repaired), -distance(key))

    key = min(PARAMETER_KEYS, key=score)
    raise InputError(file, key, f"out of range (got {params[key]!r}): M of (5) {problem}")


def payload_vector(values: Mapping[str, float] | None) -> list[float]:
    """[m_p, I_p, d_x, d_y] of a robot's optional keys (missing ones 0: no payload)."""
    return [float((values or {}).get(k, 0.0)) for k in PAYLOAD_KEYS]


def loaded_inertia_problem(
    params: Mapping[str, float], payload: Mapping[str, float] | None,
    inertia_of: Callable[[Mapping[str, float]], np.ndarray],
    payload_of: Callable[[Mapping[str, float], list[float]], np.ndarray],
) -> tuple[str, str] | None:
    """(payload key to blame, what is wrong) with M + dM, the matrix the plant integrates, or None.

    M alone is checked first (check_inertia); this is the payload's part. payload_of(params,
    [m_p, I_p, d_x, d_y]) evaluates the payload's share dM of (5). The key blamed is the payload
    key whose removal (0) leaves the best conditioned loaded M, preferring one that repairs it.
    """
    pay = dict(zip(PAYLOAD_KEYS, payload_vector(payload)))
    if not any(pay.values()):
        return None
    M = _evaluate(inertia_of, params)

    def loaded(values: Mapping[str, float]) -> np.ndarray | None:
        dM = _evaluate(lambda p: payload_of(p, [values[k] for k in PAYLOAD_KEYS]), params)
        return None if M is None or dM is None else M + dM

    problem = inertia_problem(loaded(pay))
    if problem is None:
        return None

    def score(key: str) -> tuple[bool, float]:
        repaired = loaded({**pay, key: 0.0})
        return inertia_problem(repaired) is not None, _badness(repaired)

    key = min((k for k in PAYLOAD_KEYS if pay[k]), key=score)
    alone = _badness(M)
    return key, (f"M of (5) with the payload (M + its share dM, the matrix the plant integrates) {problem}; "
                 f"without the payload its condition number is {10 ** alone:.3g}")


def check_loaded_inertia(
    params: Mapping[str, float], payload: Mapping[str, float] | None, file: str,
    inertia_of: Callable[[Mapping[str, float]], np.ndarray],
    payload_of: Callable[[Mapping[str, float], list[float]], np.ndarray],
    key_prefix: str = "",
) -> None:
    """check_inertia, then the same checks on M + dM with the robot's payload (payload_mass,
    payload_inertia, payload_dx, payload_dy; see loaded_inertia_problem). The error names
    `file` and the payload key (after `key_prefix`, e.g. "unmodeled." in a manifest)."""
    check_inertia(params, file, inertia_of)
    found = loaded_inertia_problem(params, payload, inertia_of, payload_of)
    if found is not None:
        key, problem = found
        raise InputError(file, key_prefix + key, f"out of range (got {float((payload or {})[key])!r}): {problem}")
