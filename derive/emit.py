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
        *payload_specs(model),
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


def payload_specs(model: DerivedModel) -> list[FunctionSpec]:
    """The payload's share of (5) (issue 15), derived by Euler-Lagrange (derive/lagrange.py):
    the loaded robot is (M + dM) v' + (B + dB(v)) v + tau_slip + dtau_slip = tau. The payload
    [m_p, I_p, d_x, d_y] is an input, so the plant takes it at run time; 0 is today's robot."""
    if model.payload is None:
        return []
    pay = ("payload", list(S.PAYLOAD))
    v, slip, rate = ("v", list(S.v)), ("slip", list(S.slip)), ("slip_rate", list(S.slip_rate))
    return [
        ("payload_M", [pay], model.payload.M, "Payload's share dM of the inertia matrix of (5); constant."),
        ("payload_B", [v, pay], model.payload.B, "Payload's share dB(v) of the Coriolis matrix of (5); skew."),
        ("payload_tau_slip", [v, slip, rate, pay], model.payload.tau_slip, "Payload's share of the slip torque of (5)."),
    ]


# An input: its name and its symbols, a list (a vector) or a matrix (read by [i, j]; a
# symbol that stands twice, as in a symmetric matrix, is read at its first place).
Inputs = list[tuple[str, "list[sp.Symbol] | sp.Matrix"]]
# An output: its name and its expression.
Outputs = list[tuple[str, sp.Matrix]]


def function_lines(name: str, inputs: Inputs, outputs: Outputs, doc: str, out_vars: Sequence[str] | None = None) -> list[str]:
    """The body lines that build one ca.Function: inputs, sympy.cse of all outputs, outputs."""
    lines = [f"    # {doc}"]
    in_vars = []
    seen: set[sp.Symbol] = set()
    for in_name, syms in inputs:
        var = f"{name}_{in_name}"
        mat = syms if isinstance(syms, sp.MatrixBase) else sp.Matrix(syms)
        shape = f"{mat.rows}" if mat.cols == 1 else f"{mat.rows}, {mat.cols}"
        lines.append(f"    {var} = ca.SX.sym({in_name!r}, {shape})")
        for i in range(mat.rows):
            for j in range(mat.cols):
                sym = mat[i, j]
                if sym in seen:
                    continue
                seen.add(sym)
                lines.append(f"    {sym.name} = {var}[{i}]" if mat.cols == 1 else f"    {sym.name} = {var}[{i}, {j}]")
        in_vars.append(var)
    entries = [e for _, out in outputs for e in out]
    replacements, reduced = sp.cse(entries, symbols=sp.numbered_symbols("w"), optimizations=None)
    for sym, expr in replacements:
        lines.append(f"    {sym} = {_py(expr)}")
    out_vars = list(out_vars) if out_vars is not None else [f"{name}_{n}" for n, _ in outputs]
    at = 0
    for var, (_, out) in zip(out_vars, outputs):
        rows, cols = out.shape
        text = ", ".join(_py(e) for e in reduced[at : at + rows * cols])
        at += rows * cols
        lines.append(f"    {var} = ca.reshape(ca.SX(ca.vertcat({text})), {cols}, {rows}).T")
    ins, outs = ", ".join(in_vars), ", ".join(out_vars)
    in_names = ", ".join(repr(n) for n, _ in inputs)
    out_names = ", ".join(repr(n) for n, _ in outputs)
    lines.append(
        f"    functions[{name!r}] = ca.Function({name!r}, [{ins}], [{outs}], [{in_names}], [{out_names}])"
    )
    lines.append("")
    return lines


def _function_source(spec: FunctionSpec) -> list[str]:
    name, inputs, out, doc = spec
    return function_lines(name, inputs, [(name, out)], doc, out_vars=[f"{name}_out"])


def builder_module_source(
    header_lines: Sequence[str], params: Mapping[str, float], used: Sequence[str], body: Sequence[str], what: str
) -> str:
    """A module: the header as docstring, PARAMS, and build() assigning the `used` parameters."""
    out = ['"""' + header_lines[0]]
    out += [line for line in header_lines[1:]]
    out += ['"""', "import casadi as ca", "", f"PARAMS = {dict(params)!r}", "", ""]
    out += ["def build() -> dict[str, ca.Function]:", f'    """Build the {what} for PARAMS."""']
    for name in used:
        out.append(f"    {name} = {float(params[name])!r}")
    out += ["    functions: dict[str, ca.Function] = {}", ""]
    out += list(body)
    out.append("    return functions")
    return "\n".join(out) + "\n"


def casadi_module_source(
    model: DerivedModel, params: Mapping[str, float], header_lines: Sequence[str]
) -> str:
    """Python source of a module whose `build()` returns the CasADi functions."""
    body = [line for spec in function_specs(model) for line in _function_source(spec)]
    return builder_module_source(header_lines, params, S.PARAMETER_NAMES, body, "model functions")


def _numeric(expr: sp.Expr, params: Mapping[str, float]) -> sp.Expr:
    return expr.subs({sym: sp.Float(repr(float(params[sym.name])), 17) for sym in S.PARAMETERS})


def _fmt(x: sp.Expr) -> str:
    return f"{float(x):.10g}"


def _payload_report(model: DerivedModel) -> list[str]:
    """The payload's share of M and B (issue 15), as LaTeX."""
    if model.payload is None:
        return []
    dM = model.payload.M.applyfunc(sp.factor)
    dB = model.payload.B.applyfunc(sp.factor)
    return ["## A payload's share of (5)", "",
            "Mass m_p and inertia I_p about its own centre of mass, d_x ahead of G and d_y to its left "
            "(derived by Euler-Lagrange like the robot; `payload_M`, `payload_B`, `payload_tau_slip`):", "",
            f"$$\\Delta M = {sp.latex(dM)}$$", "", f"$$\\Delta B(v) = {sp.latex(dB)}$$", ""]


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
        *_payload_report(model),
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
