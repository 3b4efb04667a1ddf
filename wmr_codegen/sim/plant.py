"""The parametric plant: the generated model functions with the Table 1 values as inputs.

There is one source of truth for the model, the `model_functions.py` that
`wmr-codegen generate` wrote. Its `build()` starts with one assignment per
parameter (`m_c = 30.0`, `a = -0.2`, ...) and is arithmetic on those names after
that, so the same text, read with each parameter bound to an entry of a CasADi
symbol instead of its number, gives the functions of (1)-(5) with the
parameters as a run-time input. The text is read by model_reader (checked, and
never run, as when the Model was loaded) and needs no SymPy.

The plant step over one sample is CasADi's own fixed-step integrator
(`casadi.integrator(..., "rk", ..., {"simplify": True})`), which is the
classical RK4 and, with `simplify`, a plain function that expands to SX and
code-generates.
"""
from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable, Mapping
from pathlib import Path

import casadi as ca

from wmr_codegen.errors import InputError
from wmr_codegen.model import MODULE, Model
from wmr_codegen.model_reader import read_model


@functools.lru_cache(maxsize=8)
def _from_source_cached(source: str, origin: str) -> tuple[dict[str, ca.Function], tuple[str, ...]]:
    program = read_model(source, origin)  # refuses anything emit.py does not write; runs nothing
    keys = tuple(program.params)
    return program.build(ca.SX.sym("params", len(keys))), keys


def parametric_functions_from_source(source: str, origin: str = MODULE) -> tuple[dict[str, ca.Function], tuple[str, ...]]:
    """The model functions of a generated module with `params` as their first input.

    Returns (functions, parameter keys in the order of the `params` vector).
    """
    return _from_source_cached(source, origin)


def model_source(model: Model) -> str:
    """The text of the generated module `model` was built from (checked against its manifest)."""
    if model.text is not None:
        return model.text
    if not (Path(model.source) / MODULE).is_file():
        raise InputError(str(model.source), None, f"no {MODULE}: the parametric plant needs the directory 'generate' wrote")
    return Model.load(model.source).text


def parametric_functions(model: Model) -> tuple[dict[str, ca.Function], tuple[str, ...]]:
    """Parametric model functions of the directory `model` came from (see module docstring)."""
    return parametric_functions_from_source(model_source(model), str(Path(model.source) / MODULE))


def plant_params(path: str | Path | Mapping[str, float], model: Model, source: str | None = None) -> dict[str, float]:
    """The plant's parameter table of `simulate --params FILE` (or a dict, named `source`), with
    the checks `generate` makes: load_params (or validate_params), then M of (5), and M + dM with
    the table's payload (the matrix the plant integrates), finite, positive definite and well
    conditioned in double (params.check_loaded_inertia, naming the key to blame), evaluated as
    the plant computes them."""
    from wmr_codegen.params import check_loaded_inertia, load_params, validate_params, load_ratings
    from wmr_codegen.ratings import validate_ratings

    if isinstance(path, Mapping):
        params, origin = validate_params(path, source or "params"), source or "params"
        ratings = validate_ratings(path, origin)
    else:
        params, origin = load_params(path), str(path)
        ratings = load_ratings(path)
    check_same_ratings(ratings, model, origin)
    inertia, payload = parametric_inertia(model)
    check_loaded_inertia(params, plant_unmodeled(path, source), origin, inertia, payload)
    return params


def check_same_ratings(ratings: Mapping[str, float], model: Model, origin: str) -> None:
    """The plant's table may repeat the model's ratings (a copy of the robot's table), never change
    them: the controller's scales and the run's default torque limit are the model's, so a
    different top_speed or torque_limit would be ignored (README, "Your own robot")."""
    for key, value in ratings.items():
        have = model.rated.get(key)
        if have != value:
            model_is = f"{have:g}" if have is not None else "not rated"
            raise InputError(origin, key, f"is {value:g}, the model's is {model_is}: ratings come from the model "
                             f"('wmr-codegen generate --params' records them); the plant's table changes the plant only")


def parametric_inertia(model: Model) -> tuple[Callable, Callable]:
    """(params -> M of (5), (params, [m_p, I_p, d_x, d_y]) -> the payload's share dM), in double,
    from the parametric functions of `model` (a model without payload_M has no payload: dM = 0)."""
    import numpy as np

    fns, keys = parametric_functions(model)

    def vec(p: Mapping[str, float]) -> np.ndarray:
        return np.array([p[k] for k in keys], dtype=float)

    def inertia(p: Mapping[str, float]) -> np.ndarray:
        return np.array(fns["M"](vec(p)))

    def payload(p: Mapping[str, float], pay: list[float]) -> np.ndarray:
        return np.array(fns["payload_M"](vec(p), pay)) if "payload_M" in fns else np.zeros((2, 2))

    return inertia, payload


def plant_unmodeled(path: str | Path | Mapping[str, object], source: str | None = None) -> dict[str, float]:
    """The optional plant keys (wmr_codegen.unmodeled: friction, payload, motor) of the plant's table
    (`simulate --params FILE`, or a dict named `source`), checked; {} when it has none."""
    from wmr_codegen.tomlio import read_toml
    from wmr_codegen.unmodeled import validate_unmodeled

    if isinstance(path, Mapping):
        return validate_unmodeled(path, source or "params")
    return validate_unmodeled(read_toml(path), str(path))


def source_digest(model: Model) -> str:
    return hashlib.sha256(model_source(model).encode()).hexdigest()


def rk4_step(
    xdot: Callable[[ca.SX, ca.SX, ca.SX, ca.SX], ca.SX], n_p: int, dt: float, substeps: int, name: str = "plant"
) -> ca.Function:
    """(x, tau, t, p) -> x(t + dt): CasADi's "rk" integrator (classical RK4) with `substeps` steps.

    `xdot(x, tau, t, p)` is the right-hand side at absolute time t; the
    integrator runs in local time over [0, dt] and t_k enters as a parameter.
    """
    x, tau, tk, tl, p = ca.SX.sym("x", 5), ca.SX.sym("tau", 2), ca.SX.sym("t_k"), ca.SX.sym("t_local"), ca.SX.sym("p", n_p)
    dae = {"x": x, "p": ca.vertcat(tau, tk, p), "t": tl, "ode": xdot(x, tau, tk + tl, p)}
    integ = ca.integrator(name, "rk", dae, 0.0, dt, {"simplify": True, "number_of_finite_elements": substeps})
    xs, taus, ts, ps = ca.SX.sym("x", 5), ca.SX.sym("tau", 2), ca.SX.sym("t"), ca.SX.sym("p", n_p)
    xf = integ(x0=xs, p=ca.vertcat(taus, ts, ps))["xf"]
    return ca.Function(f"{name}_step", [xs, taus, ts, ps], [xf], ["x", "tau", "t", "p"], ["x_next"])
