"""C export of the sampled controller step: CasADi's code plus a small designed API.

Files (under c/ of the output directory):
  wmr_step_double.c, wmr_step_float.c   CasADi's code of `wmr_step`, one per precision
  wmr_controller.h, wmr_controller.c    the API: state struct, init, step (no heap, reentrant)
`generate` adds the estimator's (estimator/cexport.py), the plant's (plant_export.py) and the
example and build files of the whole folder (firmware_example.py: main.c, Makefile, CMakeLists.txt).

The non-Python templates are files of their own in wmr_codegen/templates/.

The float variant is CasADi's code with every math call and literal made
single precision, so that it compiles under -Wdouble-promotion -Wfloat-conversion.
"""
from __future__ import annotations

import re
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from string import Template

import casadi as ca

from wmr_codegen.cfiles import SOURCES
from wmr_codegen.controller.core import DIAG_NAMES, N_DIAG, Controller

STEP_NAMES = {"double": "wmr_step_d", "float": "wmr_step_f"}

_MATH = (
    "sin cos tan asin acos atan atan2 sinh cosh tanh exp log log10 sqrt pow fabs fmax fmin "
    "floor ceil fmod copysign erf"
).split()
_MATH_RE = re.compile(r"\b(" + "|".join(_MATH) + r")\(")
_LITERAL_RE = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")
_KERNEL_RE = re.compile(
    r"^((?:static )?int \w+\(const casadi_real\*\* arg, casadi_real\*\* res, casadi_int\* iw, casadi_real\* w, int mem\) \{)$",
    re.M,
)
_RELEASE_RE = re.compile(r"^(void \w+_release\(int mem\) \{)$", re.M)


def arithmetic_operation_count(f: ca.Function) -> int:
    """Instructions of an SX function that compute something (not inputs, outputs, constants)."""
    skip = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER}
    return sum(1 for k in range(f.n_instructions()) if f.instruction_id(k) not in skip)


def _renamed(f: ca.Function, name: str) -> ca.Function:
    ins = f.sx_in()
    return ca.Function(name, ins, f.call(ins), f.name_in(), f.name_out())


def _silence_unused(code: str) -> str:
    """CasADi leaves work pointers unused in small kernels; -Wextra -Werror would stop."""
    code = _KERNEL_RE.sub(r"\1\n  (void)arg; (void)res; (void)iw; (void)w; (void)mem;", code)
    return _RELEASE_RE.sub(r"\1\n  (void)mem;", code)


_FMAX_BODY_RE = re.compile(r"(casadi_real casadi_fmax\(casadi_real x, casadi_real y\) \{\n)(.*?\n)(\})", re.S)
_FMIN_BODY_RE = re.compile(r"(casadi_real casadi_fmin\(casadi_real x, casadi_real y\) \{\n)(.*?\n)(\})", re.S)


def _inline_fmax(code: str) -> str:
    """Float kernel: casadi_fmax (and casadi_fmin, where used) as a compare, not fmaxf().

    A Cortex-M4 has no max instruction, so newlib's fmaxf is a call of about 40
    instructions with NaN classification; the kernel calls it 25 times a step. For
    non-NaN operands the two are the same (CasADi uses this very compare before C99);
    a NaN is propagated instead of dropped, which the API then refuses (WMR_ERR_OUTPUT).
    """
    new, n = _FMAX_BODY_RE.subn(r"\1  return x>y ? x : y;\n\3", code)
    if n != 1:
        raise RuntimeError("CasADi's casadi_fmax helper has changed; update cexport._inline_fmax")
    new, n_min = _FMIN_BODY_RE.subn(r"\1  return x<y ? x : y;\n\3", new)
    if n_min == 0 and "casadi_fmin(" in new:
        raise RuntimeError("CasADi's casadi_fmin helper has changed; update cexport._inline_fmax")
    return new


_ARG_CHECK_RE = re.compile(r"\barg\[(\d+)\]\? (arg\[\1\]\[\d+\]) : 0")
_RES_CHECK_RE = re.compile(r"\bif \(res\[(\d+)\]!=0\) ")


def drop_null_checks(code: str, keep_results: frozenset[int] = frozenset()) -> str:
    """Float kernels: no NULL test per element on the inputs, nor on the results but `keep_results`.

    The C around a kernel (wmr_controller.c, wmr_estimator.c) always passes these pointers;
    CasADi's generic kernel tests each of them on every element (about 100 tests a step of
    the controller), which costs Cortex-M4 code size and cycles. Values are unchanged. The
    controller keeps its diag (result 2) test: its caller may pass NULL there.
    """
    code, n_arg = _ARG_CHECK_RE.subn(r"\2", code)
    n_res = 0

    def drop(m: re.Match) -> str:
        nonlocal n_res
        if int(m.group(1)) in keep_results:
            return m.group(0)
        n_res += 1
        return ""

    code = _RES_CHECK_RE.sub(drop, code)
    if n_arg == 0 or n_res == 0:
        raise RuntimeError("CasADi's argument checks have changed; update cexport.drop_null_checks")
    return code


_EXP_FLOOR_RE = re.compile(r"^  (a\d+)=casadi_fmax\(\1,(a\d+)\);\n  \1=expf\(\1\);$", re.M)


def _exp_of_floor(code: str) -> str:
    """Float kernel: exp(fmax(x, floor)) of the clamped Gaussians as x > floor ? exp(x) : exp(floor).

    The same value for every x (NaN included: both give exp(floor)), but the compiler folds
    exp(floor) of the literal floor at compile time, so a Gaussian that is clamped (an input
    far from the centres, the usual case in the printed examples) costs no expf call on
    the Cortex-M4 (about 70 instructions each). Left as is where the pattern is absent.
    """
    return _EXP_FLOOR_RE.sub(r"  \1=(\1>\2 ? expf(\1) : expf(\2));", code)


_ASSIGN_RE = re.compile(r"^\s*(a\d+)=(.*);$")
_POWF_RE = re.compile(r"powf\((a\d+),(a\d+)\)")
_FLOAT_LITERAL_RE = re.compile(r"^([0-9.]+(?:[eE][+-]?\d+)?)f$")


def _cbrt_of_third(code: str) -> str:
    """Float kernel: powf(|x|, 1/3) as cbrtf(|x|), for alpha = 1/3 of (19).

    CasADi has no cube root, so sgn^(1/3) arrives as powf of a fabs and the literal 1/3.
    cbrtf is within an ULP of it for x >= 0 and costs a fraction of powf on a
    Cortex-M4. The kernel is straight-line code, so the last assignment of each
    variable tells whether it holds the literal 1/3 and whether the base is a fabs.
    The double kernel keeps pow: it must equal CasADi bit for bit.
    """
    last: dict[str, str] = {}
    out = []
    for line in code.splitlines():
        def swap(m: re.Match) -> str:
            base, expo = last.get(m.group(1), ""), last.get(m.group(2), "")
            lit = _FLOAT_LITERAL_RE.match(expo)
            if lit and abs(float(lit.group(1)) - 1.0 / 3.0) < 1e-15 and base.startswith(("casadi_fabs(", "fabsf(")):
                return f"cbrtf({m.group(1)})"
            return m.group(0)

        line = _POWF_RE.sub(swap, line)
        a = _ASSIGN_RE.match(line)
        if a:
            last[a.group(1)] = a.group(2)
        out.append(line)
    return "\n".join(out) + "\n"


def to_single_precision(code: str) -> str:
    """Make every math call and floating literal single precision, outside comments."""
    out = []
    in_comment = False
    for line in code.splitlines():
        stripped = line.lstrip()
        if in_comment or stripped.startswith(("/*", "*", "//", "#")):
            in_comment = (in_comment or stripped.startswith("/*")) and "*/" not in line
            out.append(line)
            continue
        line = _MATH_RE.sub(lambda m: m.group(1) + "f(", line)
        line = _LITERAL_RE.sub(lambda m: m.group(1) + "f", line)
        out.append(line)
    return "\n".join(out) + "\n"


def kernel_function(controller: Controller, precision: str) -> ca.Function:
    """The function exported as C for one precision, cut from core's step_export.

    double: (tau, mem_next, diag), which is CasADi's step, so the double C equals it bit
    for bit. float: (tau, mem_next[n_adapt:], diag, adapt_inc); the API adds adapt_inc
    to the adaptive states with a Kahan sum. Each kernel computes only what its API uses,
    which keeps the Cortex-M4 text small.
    """
    if controller.step_export is None:
        raise ValueError("this Controller has no step_export; build it with controller.core.build_controller")
    f = controller.step_export
    ins = f.sx_in()
    tau, mem_next, diag, inc = f.call(ins)
    if precision == "double":
        outs, names = [tau, mem_next, diag], ["tau", "mem_next", "diag"]
    else:
        outs, names = [tau, mem_next[controller.n_adapt :], diag, inc], ["tau", "mem_tail", "diag", "adapt_inc"]
    # cse merges structurally equal subexpressions (the model functions each recompute
    # sin(theta) and cos(theta)): the same IEEE operations on the same operands, so the
    # values are bit-identical, with 4 sin/cos fewer on the target.
    return ca.Function(STEP_NAMES[precision], ins, outs, f.name_in(), names, {"cse": True})


def step_source(controller: Controller, precision: str, banner: str) -> str:
    """CasADi's C code of the step for one precision, with wmr-codegen's banner."""
    f = kernel_function(controller, precision)
    opts = {"with_header": False, "casadi_int": "int", "with_export": False,
            "casadi_real": "float" if precision == "float" else "double"}
    cg = ca.CodeGenerator(SOURCES[precision][:-2], opts)
    cg.add(f)
    code = _silence_unused(cg.dump())
    if precision == "float":
        code = _cbrt_of_third(_exp_of_floor(drop_null_checks(_inline_fmax(to_single_precision(code)), keep_results=frozenset({2}))))
    return banner + code


def _c_banner(lines: list[str]) -> str:
    return "/*\n" + "".join(f" * {line}".rstrip() + "\n" for line in lines) + " */\n"


def _c_literal_array(values) -> str:
    rows = []
    vals = [f"{float(v):.17e}" for v in values]
    for i in range(0, len(vals), 3):
        rows.append("    " + ", ".join(f"WMR_LIT({v})" for v in vals[i : i + 3]))
    return ",\n".join(rows)


def template_text(name: str) -> str:
    """A non-Python template shipped in wmr_codegen/templates/ (package data)."""
    return resources.files("wmr_codegen").joinpath("templates", name).read_text(encoding="utf-8")


def render_template(name: str, **values: object) -> str:
    """A template with its ${placeholders} filled; a missing value is an error, not a blank."""
    return Template(template_text(name)).substitute({k: str(v) for k, v in values.items()})


def header_source(controller: Controller, banner_lines: list[str]) -> str:
    f = kernel_function(controller, "double")
    kernels = [f, kernel_function(controller, "float")]
    ops = arithmetic_operation_count(f)
    diag_doc = ", ".join(f"{i}: {n}" for i, n in enumerate(DIAG_NAMES))
    lines = banner_lines + [
        f"Operation count of one step: {ops} arithmetic operations ({f.n_instructions()} CasADi instructions).",
        "",
        "Build with wmr_step_double.c, or with -DWMR_USE_FLOAT and wmr_step_float.c (single",
        "precision throughout). Nothing is allocated: all memory is in wmr_controller_state,",
        "which the caller owns; there is no global state, so several controllers may coexist.",
    ]
    return render_template(
        "wmr_controller.h.in", banner=_c_banner(lines), n_mem=controller.n_mem, n_adapt=controller.n_adapt, n_diag=N_DIAG,
        diag_doc=diag_doc, ops=ops, sz_arg=max(k.sz_arg() for k in kernels), sz_res=max(k.sz_res() for k in kernels),
        sz_iw=max(1, *(k.sz_iw() for k in kernels)), sz_w=max(1, *(k.sz_w() for k in kernels)), n_sigma=controller.config.n_sigma,
        limits=limits_block(controller),
    )


_LIMITS_DOC = {
    "top_speed": ("WMR_TOP_SPEED", "rad/s: the robot's rated top wheel speed (0: its table has no rating)"),
    "torque_limit": ("WMR_TORQUE_LIMIT", "N m: the rated peak torque of each drive; clip to it (0: not rated)"),
    "v_max": ("WMR_V_MAX", "rad/s: the bound the controller keeps each wheel command within (0: none)"),
    "speed_scale": ("WMR_SPEED_SCALE", "rad/s: the top speed the controller's normalized keys were scaled with"),
    "torque_scale": ("WMR_TORQUE_SCALE", "N m: the torque scale they were scaled with"),
}


def limits_block(controller: Controller) -> str:
    """#define lines of the robot's ratings and the controller's limits (wmr_codegen.ratings)."""
    lines = []
    for key, value in controller.limits:
        name, doc = _LIMITS_DOC[key]
        lines.append(f"#define {name} {float(value)!r} /* {doc} */")
    return "\n".join(lines) + ("\n" if lines else "")


def api_source(controller: Controller, banner_lines: list[str], digest: str) -> str:
    return render_template(
        "wmr_controller.c.in", banner=_c_banner(banner_lines), step_float=STEP_NAMES["float"],
        step_double=STEP_NAMES["double"], mem0=_c_literal_array(controller.mem0), digest=digest,
    )


def render_c(controller: Controller, banner_lines: list[str], digest: str) -> dict[str, bytes]:
    """The controller's C files, keyed by their path under the output directory."""
    banner = _c_banner(banner_lines)
    files = {
        "c/wmr_controller.h": header_source(controller, banner_lines),
        "c/wmr_controller.c": api_source(controller, banner_lines, digest),
    }
    for precision, name in SOURCES.items():
        files[f"c/{name}"] = step_source(controller, precision, banner)
    return {k: v.encode() for k, v in files.items()}


def c_banner_lines(versions: Mapping[str, str], digest: str, law: str) -> list[str]:
    return [
        f"Generated by wmr-codegen {versions['wmr-codegen']} (CasADi {versions['casadi']}, SymPy {versions['sympy']}).",
        f"Robust adaptive tracking controller, law '{law}': (11)-(23) with (36)-(37).",
        f"Parameters and configuration SHA-256: {digest}",
        "Do not edit: regenerate with `wmr-codegen generate`.",
    ]


def export_c(controller: Controller, params: Mapping[str, float], dest: Path) -> Path:
    """Write the C export of this very controller under dest/c, stamped like `generate` would."""
    from wmr_codegen.provenance import inputs_hash, tool_versions

    dest = Path(dest)
    digest = inputs_hash(params, {"config": controller.config.to_dict()})
    for rel, data in render_c(controller, c_banner_lines(tool_versions(), digest, controller.config.law), digest).items():
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        (dest / rel).write_bytes(data)
    return dest / "c"
