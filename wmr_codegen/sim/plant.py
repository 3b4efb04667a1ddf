"""The parametric plant: the generated model functions with the Table 1 values as inputs.

There is one source of truth for the model, the `model_functions.py` that
`wmr-codegen generate` wrote. Its `build()` starts with one assignment per
parameter (`m_c = 30.0`, ...) and is arithmetic on those names after that, so
the same text, with those assignments replaced by entries of a CasADi symbol,
gives the functions of (1)-(5) with the parameters as a run-time input. The
rewrite is done on the syntax tree, checked (every parameter replaced exactly
once, nothing else touched) and needs no SymPy.

The plant step over one sample is CasADi's own fixed-step integrator
(`casadi.integrator(..., "rk", ..., {"simplify": True})`), which is the
classical RK4 and, with `simplify`, a plain function that expands to SX and
code-generates.
"""
from __future__ import annotations

import ast
import functools
import hashlib
from collections.abc import Callable
from pathlib import Path

import casadi as ca

from wmr_codegen.errors import InputError
from wmr_codegen.model import Model

MODULE = "model_functions.py"
_P_NAME, _F_NAME = "_wmr_params", "_wmr_function"


class _Parametrise(ast.NodeTransformer):
    """Turn `ca.Function(name, ins, outs, in_names, out_names)` into `_wmr_function(...)`."""

    def __init__(self) -> None:
        self.calls = 0

    def visit_Call(self, node: ast.Call) -> ast.AST:
        self.generic_visit(node)
        f = node.func
        if isinstance(f, ast.Attribute) and f.attr == "Function" and isinstance(f.value, ast.Name) and f.value.id == "ca":
            self.calls += 1
            node.func = ast.Name(id=_F_NAME, ctx=ast.Load())
        return node


def _rewrite(source: str, origin: str) -> tuple[ast.Module, dict[str, float]]:
    tree = ast.parse(source, filename=origin)
    params = None
    build = None
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "PARAMS" for t in node.targets):
            params = ast.literal_eval(node.value)
        if isinstance(node, ast.FunctionDef) and node.name == "build":
            build = node
    if not isinstance(params, dict) or build is None:
        raise InputError(origin, None, "not a model module written by 'wmr-codegen generate' (no PARAMS or build())")
    keys = list(params)
    seen: list[str] = []
    for stmt in build.body:
        if (
            isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name)
            and stmt.targets[0].id in params and isinstance(stmt.value, ast.Constant)
        ):
            name = stmt.targets[0].id
            stmt.value = ast.Subscript(
                value=ast.Name(id=_P_NAME, ctx=ast.Load()), slice=ast.Constant(keys.index(name)), ctx=ast.Load()
            )
            seen.append(name)
    if sorted(seen) != sorted(keys):
        raise InputError(origin, None, f"build() does not assign each parameter once as a constant (found {seen})")
    t = _Parametrise()
    t.visit(build)
    if t.calls == 0:
        raise InputError(origin, None, "build() creates no casadi.Function")
    return ast.fix_missing_locations(tree), {k: float(v) for k, v in params.items()}


@functools.lru_cache(maxsize=8)
def _from_source_cached(source: str, origin: str) -> tuple[dict[str, ca.Function], tuple[str, ...]]:
    tree, params = _rewrite(source, origin)
    keys = tuple(params)
    P = ca.SX.sym("params", len(keys))

    def function(name, ins, outs, in_names, out_names):
        return ca.Function(name, [P, *ins], outs, ["params", *in_names], out_names)

    namespace: dict = {"__name__": "_wmr_parametric_model", _P_NAME: P, _F_NAME: function}
    exec(compile(tree, origin, "exec"), namespace)
    return namespace["build"](), keys


def parametric_functions_from_source(source: str, origin: str = MODULE) -> tuple[dict[str, ca.Function], tuple[str, ...]]:
    """The model functions of a generated module with `params` as their first input.

    Returns (functions, parameter keys in the order of the `params` vector).
    """
    return _from_source_cached(source, origin)


def model_source(model: Model) -> str:
    """The text of the generated module `model` was loaded from."""
    path = Path(model.source) / MODULE
    if not path.is_file():
        raise InputError(str(model.source), None, f"no {MODULE}: the parametric plant needs the directory 'generate' wrote")
    return path.read_text()


def parametric_functions(model: Model) -> tuple[dict[str, ca.Function], tuple[str, ...]]:
    """Parametric model functions of the directory `model` came from (see module docstring)."""
    return parametric_functions_from_source(model_source(model), str(Path(model.source) / MODULE))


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
