"""C export of the plant: xdot of (1)-(5) and one RK4 step over dt, parameters as inputs.

Files (under c/ of the output directory, next to the controller):
  wmr_plant.h, wmr_plant.c              the API (caller-owned memory, work on the stack, no heap)
  wmr_plant_double.c, wmr_plant_float.c CasADi's kernels, one per precision

Both kernels come from the parametric model functions of sim/plant.py (the
generated model_functions.py with its parameters as an input) and CasADi's
"rk" integrator, the same functions the compiled closed loop is built from.
A firmware or hardware-in-the-loop rig can run the model on board.
"""
from __future__ import annotations

from importlib import resources
from string import Template

import casadi as ca

from wmr_codegen.cexport import _silence_unused, to_single_precision
from wmr_codegen.sim.plant import parametric_functions_from_source

KERNELS = {"double": "wmr_plant_double.c", "float": "wmr_plant_float.c"}
_SUFFIX = {"double": "d", "float": "f"}


def plant_functions(model_source: str) -> tuple[ca.Function, ca.Function, tuple[str, ...]]:
    """(xdot, step, parameter keys): xdot(params, x, tau, slip, slip_rate, tau_dist) and
    step(params, x, tau, slip, slip_rate, tau_dist, dt) -> x_next (RK4, inputs held over dt)."""
    fns, keys = parametric_functions_from_source(model_source)
    xdot = fns["xdot"]
    P, x, tau = ca.SX.sym("params", len(keys)), ca.SX.sym("x", 5), ca.SX.sym("tau", 2)
    slip, slip_rate, dist, dt, s = ca.SX.sym("slip", 3), ca.SX.sym("slip_rate", 3), ca.SX.sym("tau_dist", 2), ca.SX.sym("dt"), ca.SX.sym("s")
    held = ca.vertcat(P, tau, slip, slip_rate, dist, dt)
    # Local time s in [0, 1] and the right-hand side scaled by dt: RK4 with step dt, dt an input.
    ode = dt * xdot(P, x, tau, slip, slip_rate, dist)
    integ = ca.integrator("wmr_plant_rk", "rk", {"x": x, "p": held, "t": s, "ode": ode}, 0.0, 1.0,
                          {"simplify": True, "number_of_finite_elements": 1})
    ins = [P, x, tau, slip, slip_rate, dist, dt]
    names = ["params", "x", "tau", "slip", "slip_rate", "tau_dist", "dt"]
    step = ca.Function("wmr_plant_step", ins, [integ(x0=x, p=held)["xf"]], names, ["x_next"])
    xdot_f = ca.Function("wmr_plant_xdot", ins[:6], [xdot(P, x, tau, slip, slip_rate, dist)], names[:6], ["xdot"])
    return xdot_f, step, keys


def _renamed(f: ca.Function, name: str) -> ca.Function:
    ins = f.sx_in()
    return ca.Function(name, ins, f.call(ins), f.name_in(), f.name_out())


def kernel_source(xdot: ca.Function, step: ca.Function, precision: str, banner: str) -> str:
    opts = {"with_header": False, "casadi_int": "int", "with_export": False,
            "casadi_real": "float" if precision == "float" else "double"}
    cg = ca.CodeGenerator(KERNELS[precision][:-2], opts)
    cg.add(_renamed(xdot, f"wmr_plant_xdot_{_SUFFIX[precision]}"))
    cg.add(_renamed(step, f"wmr_plant_step_{_SUFFIX[precision]}"))
    code = _silence_unused(cg.dump())
    if precision == "float":
        code = to_single_precision(code)
    return banner + code


def _banner(lines: list[str]) -> str:
    return "/*\n" + "".join(f" * {line}".rstrip() + "\n" for line in lines) + " */\n"


def _template(name: str) -> Template:
    return Template((resources.files("wmr_codegen") / "templates" / name).read_text())


def render_plant_c(model_source: str, params: dict[str, float], header: list[str]) -> dict[str, bytes]:
    """{relative path: bytes} of the plant's C files; `header` says what generated them."""
    xdot, step, keys = plant_functions(model_source)
    # Work sizes (arg, res, iw, w) of each kernel for the stack arrays of the API.
    sx, ss = xdot.sz_w(), step.sz_w()
    lines = header + [
        f"Operations: xdot {xdot.n_instructions()} CasADi instructions, one RK4 step {step.n_instructions()}.",
        "Build with wmr_plant.c and wmr_plant_double.c, or with -DWMR_USE_FLOAT and wmr_plant_float.c.",
    ]
    banner = _banner(lines)
    subs = {
        "banner": banner, "n_params": len(keys), "param_doc": ", ".join(keys),
        "xdot_d": "wmr_plant_xdot_d", "step_d": "wmr_plant_step_d", "xdot_f": "wmr_plant_xdot_f", "step_f": "wmr_plant_step_f",
        "xdot_sz_w": max(1, sx), "step_sz_w": max(1, ss), "sz_iw": max(1, xdot.sz_iw(), step.sz_iw()),
        "xdot_sz_arg": max(6, xdot.sz_arg()), "xdot_sz_res": max(1, xdot.sz_res()),
        "step_sz_arg": max(7, step.sz_arg()), "step_sz_res": max(1, step.sz_res()),
        "default_params": "\n".join(f"    params[{i}] = WMR_PLIT({float(params[k]):.17e}); /* {k} */" for i, k in enumerate(keys)),
    }
    files = {
        "c/wmr_plant.h": _template("wmr_plant.h.tmpl").substitute(subs),
        "c/wmr_plant.c": _template("wmr_plant.c.tmpl").substitute(subs),
    }
    for precision, name in KERNELS.items():
        files[f"c/{name}"] = kernel_source(xdot, step, precision, banner)
    return {k: v.encode() for k, v in files.items()}
