"""Text emitted from the symbolic model: a CasADi builder module and a report.

Both are pure functions of the derived model, the parameter values and a
header, so regeneration is byte-identical. The builder module needs CasADi
only; SymPy is not imported when it is loaded.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from derive import symbols as S
from derive.model import TAU_DIST, X, DerivedModel


class CasadiPrinter(PythonCodePrinter):
    """Python code printer that calls casadi (imported as `ca`) instead of math."""

    def _module_format(self, fqn: str, register: bool = True) -> str:
        if fqn.startswith("math."):
            return "ca." + fqn[len("math.") :]
        return super()._module_format(fqn, register)


_PRINTER = CasadiPrinter({"fully_qualified_modules": True, "standard": "python3"})


def _py(expr: sp.Expr) -> str:
    return _PRINTER.doprint(expr)


# (function name, [(input name, symbols)], output expression, docstring)
FunctionSpec = tuple[str, list[tuple[str, list[sp.Symbol]]], sp.Matrix, str]


def function_specs(model: DerivedModel) -> list[FunctionSpec]:
    """The functions the numeric stage loads, with their inputs and equation numbers."""
    zeta = [S.zeta_1, S.zeta_2]
    return [
        ("M", [], model.reduced.M, "Inertia matrix M of (5); constant."),
        ("B", [("v", list(S.v))], model.reduced.B, "Centrifugal and Coriolis matrix B(v) of (5)."),
        (
            "tau_slip",
            [("v", list(S.v)), ("slip", list(S.slip)), ("slip_rate", list(S.slip_rate))],
            model.reduced.tau_slip,
            "Slip-induced torque: M v' + B(v) v + tau_slip = tau at the given slip.",
        ),
        (
            "xdot",
            [
                ("x", list(X)),
                ("tau", list(S.tau)),
                ("slip", list(S.slip)),
                ("slip_rate", list(S.slip_rate)),
                ("tau_dist", list(TAU_DIST)),
            ],
            model.xdot,
            "Plant: pose rates from (3) with (1)-(2), wheel accelerations from (5).",
        ),
        ("h", [("zeta", zeta)], model.target.h, "h(zeta) of (12)."),
        (
            "det_h",
            [("zeta", zeta)],
            sp.Matrix([sp.factor(model.target.h.det())]),
            "det h(zeta) in closed form (Remark 2, sign corrected); exact where h h^T is not.",
        ),
        (
            "chi",
            [("zeta", zeta), ("slip", list(S.slip))],
            model.target.chi,
            "Slip term chi(zeta, slip) of (12).",
        ),
    ]


def _function_source(spec: FunctionSpec) -> list[str]:
    name, inputs, out, doc = spec
    lines = [f"    # {doc}"]
    in_names = []
    for in_name, syms in inputs:
        var = f"{name}_{in_name}"
        lines.append(f"    {var} = ca.SX.sym({in_name!r}, {len(syms)})")
        for i, sym in enumerate(syms):
            lines.append(f"    {sym.name} = {var}[{i}]")
        in_names.append((in_name, var))
    replacements, reduced = sp.cse(list(out), symbols=sp.numbered_symbols("w"), optimizations=None)
    for sym, expr in replacements:
        lines.append(f"    {sym} = {_py(expr)}")
    rows, cols = out.shape
    entries = ", ".join(_py(e) for e in reduced)
    lines.append(f"    {name}_out = ca.reshape(ca.SX(ca.vertcat({entries})), {cols}, {rows}).T")
    ins = ", ".join(var for _, var in in_names)
    names = ", ".join(repr(n) for n, _ in in_names)
    lines.append(
        f"    functions[{name!r}] = ca.Function({name!r}, [{ins}], [{name}_out], [{names}], [{name!r}])"
    )
    lines.append("")
    return lines


def casadi_module_source(
    model: DerivedModel, params: Mapping[str, float], header_lines: Sequence[str]
) -> str:
    """Python source of a module whose `build()` returns the CasADi functions."""
    out = ['"""' + header_lines[0]]
    out += [line for line in header_lines[1:]]
    out += ['"""', "import casadi as ca", "", f"PARAMS = {dict(params)!r}", "", ""]
    out += ["def build() -> dict[str, ca.Function]:", '    """Build the model functions for PARAMS."""']
    for name in S.PARAMETER_NAMES:
        out.append(f"    {name} = {float(params[name])!r}")
    out += ["    functions: dict[str, ca.Function] = {}", ""]
    for spec in function_specs(model):
        out += _function_source(spec)
    out.append("    return functions")
    return "\n".join(out) + "\n"


def _numeric(expr: sp.Expr, params: Mapping[str, float]) -> sp.Expr:
    return expr.subs({sym: sp.Float(repr(float(params[sym.name])), 17) for sym in S.PARAMETERS})


def _fmt(x: sp.Expr) -> str:
    return f"{float(x):.10g}"


def report_markdown(
    model: DerivedModel, params: Mapping[str, float], header_lines: Sequence[str]
) -> str:
    """A readable model report: the LaTeX of M, B, tau_slip, h and chi, and M in numbers."""
    M_num = model.reduced.M.applyfunc(lambda e: _numeric(e, params))
    eig = sorted(float(_numeric(e, params)) for e in model.eigenvalues)
    lines = ["# Model report", ""]
    lines += [f"> {line}" if line else ">" for line in header_lines]
    lines += ["", "## Parameters", "", "| symbol | value |", "| --- | --- |"]
    lines += [f"| `{n}` | {float(params[n])!r} |" for n in S.PARAMETER_NAMES]
    lines += [
        "",
        "## Slip kinematics (1)-(3)",
        "",
        "Solved from the perturbed constraints (4):",
        "",
        f"$$\\vartheta = {sp.latex(model.kinematics.forward_speed)}$$",
        "",
        f"$$\\omega = {sp.latex(model.kinematics.yaw_rate)}$$",
        "",
        f"$$\\dot\\eta = {sp.latex(model.kinematics.lateral_speed)}$$",
        "",
        "## Dynamics (5): M v' + B(v) v + tau_slip = tau",
        "",
        f"$$M = {sp.latex(model.reduced.M)}$$",
        "",
        f"$$B(v) = {sp.latex(model.reduced.B)}$$",
        "",
        f"$$\\tau_{{slip}} = {sp.latex(model.reduced.tau_slip)}$$",
        "",
        "## Body-frame target kinematics (12)",
        "",
        f"$$h = {sp.latex(model.target.h)}$$",
        "",
        f"$$\\chi = {sp.latex(model.target.chi)}$$",
        "",
        f"$$\\det h = {sp.latex(sp.factor(model.target.h.det()))}$$",
        "",
        "## M for this parameter set",
        "",
        "| | col 1 | col 2 |",
        "| --- | --- | --- |",
        f"| row 1 | {_fmt(M_num[0, 0])} | {_fmt(M_num[0, 1])} |",
        f"| row 2 | {_fmt(M_num[1, 0])} | {_fmt(M_num[1, 1])} |",
        "",
        f"Property 1 bounds (eigenvalues of M): M1 = {eig[0]:.10g}, M2 = {eig[1]:.10g} (kg m^2).",
        "",
    ]
    return "\n".join(lines)
