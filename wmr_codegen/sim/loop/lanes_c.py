"""C for an SX function that evaluates L runs at once ("lanes"), the runs innermost.

CasADi's own code generator writes scalar straight-line code; a compiler
cannot vectorise it across runs. This emitter walks the same SX algorithm
(`Function.instruction_*`) and writes one SSA statement per instruction on
a value type V:

- lanes > 1: V is a GCC/Clang vector of `lanes` doubles (vector extensions),
  so +, -, *, /, comparisons and selections are one SIMD instruction for all
  lanes; elementary functions (sin, cos, exp, pow, ...) are lane loops that
  call the scalar libm, so every lane computes what the scalar build computes,
  bit for bit;
- lanes == 1: V is double and the code is plain C99 (the scalar fallback, for
  any compiler).

Both modes define every operation by the same formula (comparisons give 1.0 or
0.0, fmin(a, b) = (b < a || a != a) ? b : a, ...), so the lane build equals the
scalar build exactly. Both equal CasADi's virtual machine to rounding: they
differ from it in the sign of a zero fmin/fmax result, and where several
divisions share a denominator d, which both builds compute as products with
1/d (one rounding more, within an ulp of each quotient).

Inputs named in `shared` are the same for every lane (the sample index):
instructions that depend on them and on constants only (the reference
trajectory and the slip signals of (31) at t_k) are computed once per sample
as scalars, not once per lane.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

# Elementary functions: lane loops over the scalar libm (exact, the same in both modes).
_UNARY_LIBM = {
    ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan", ca.OP_EXP: "exp", ca.OP_LOG: "log",
    ca.OP_ASIN: "asin", ca.OP_ACOS: "acos", ca.OP_ATAN: "atan", ca.OP_SINH: "sinh", ca.OP_COSH: "cosh",
    ca.OP_TANH: "tanh", ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil", ca.OP_ERF: "erf", ca.OP_SQRT: "sqrt",
    ca.OP_ASINH: "asinh", ca.OP_ACOSH: "acosh", ca.OP_ATANH: "atanh", ca.OP_LOG1P: "log1p", ca.OP_EXPM1: "expm1",
}
_BINARY_LIBM = {ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow", ca.OP_ATAN2: "atan2", ca.OP_FMOD: "fmod",
                ca.OP_COPYSIGN: "copysign", ca.OP_HYPOT: "hypot"}
_ARITH = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
_COMPARE = {ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!="}


class UnsupportedOperation(ValueError):
    """The SX function uses an operation this emitter does not translate."""


# Each operation by one formula in the two modes: (plain C99 on doubles, GCC vectors whose
# comparisons give all-ones lanes). Operands are {a} and {b}.
_FORMULAS: dict[int, tuple[str, str]] = {
    **{op: (f"{{a}} {sym} {{b}}", f"{{a}} {sym} {{b}}") for op, sym in _ARITH.items()},
    **{op: (f"({{a}} {sym} {{b}}) ? 1.0 : 0.0", f"WMR_TRUTH({{a}} {sym} {{b}})") for op, sym in _COMPARE.items()},
    ca.OP_NEG: ("-{a}", "-{a}"),
    ca.OP_SQ: ("{a} * {a}", "{a} * {a}"),
    ca.OP_TWICE: ("{a} + {a}", "{a} + {a}"),
    ca.OP_INV: ("1.0 / {a}", "WMR_ONE / {a}"),
    ca.OP_AND: ("({a} != 0 && {b} != 0) ? 1.0 : 0.0", "WMR_TRUTH(({a} != 0) & ({b} != 0))"),
    ca.OP_OR: ("({a} != 0 || {b} != 0) ? 1.0 : 0.0", "WMR_TRUTH(({a} != 0) | ({b} != 0))"),
    ca.OP_NOT: ("({a} == 0) ? 1.0 : 0.0", "WMR_TRUTH({a} == 0)"),
    ca.OP_IF_ELSE_ZERO: ("({a} != 0) ? {b} : 0.0", "(V)((VI)({a} != 0) & (VI){b})"),
    ca.OP_FABS: ("fabs({a})", "(V)((VI){a} & WMR_ABS_MASK)"),
    ca.OP_FMIN: ("({b} < {a} || {a} != {a}) ? {b} : {a}", "WMR_SELECT(({b} < {a}) | ({a} != {a}), {b}, {a})"),
    ca.OP_FMAX: ("({b} > {a} || {a} != {a}) ? {b} : {a}", "WMR_SELECT(({b} > {a}) | ({a} != {a}), {b}, {a})"),
    ca.OP_SIGN: ("({a} < 0) ? -1.0 : (({a} > 0) ? 1.0 : {a})", "WMR_SELECT({a} < 0, -WMR_ONE, WMR_SELECT({a} > 0, WMR_ONE, {a}))"),
    **{op: (f"{fn}({{a}})", f"wmr_v_{fn}({{a}})") for op, fn in _UNARY_LIBM.items()},
    **{op: (f"{fn}({{a}}, {{b}})", f"wmr_v_{fn}({{a}}, {{b}})") for op, fn in _BINARY_LIBM.items()},
}


def _formula(op: int, mode: int) -> str:
    try:
        return _FORMULAS[op][mode]
    except KeyError:
        raise UnsupportedOperation(f"SX operation {op} has no C translation here") from None


def _scalar_expr(op: int, a: str, b: str) -> str:
    """The plain-C99 expression of one operation on doubles a, b."""
    return _formula(op, 0).format(a=a, b=b)


def _vector_expr(op: int, a: str, b: str) -> str:
    """The same operation on vectors a, b (GCC vector extensions; masks are all-ones lanes)."""
    return _formula(op, 1).format(a=a, b=b)


# glibc's libmvec (x86-64): vector sin, cos, exp and pow, <= 4 ULP, by lane count (SSE2, AVX2, AVX-512).
LIBMVEC = {2: "b", 4: "d", 8: "e"}
_LIBMVEC_FNS = {"sin": "v", "cos": "v", "exp": "v", "pow": "vv"}


def prelude(lanes: int, vmath: str = "libm", width: int = 8) -> str:
    """Types and helpers of the lane code (one copy per translation unit).

    vmath "libm": elementary functions are lane loops over the scalar libm, so every
    lane equals the scalar build bit for bit; "libmvec": sin, cos, exp and pow are
    glibc's vector functions (x86-64 only; within 4 ULP of libm, docs/DECISIONS.md).
    The scalar build with "libmvec" calls the `width`-lane variant on a broadcast value
    and keeps lane 0, so that it equals the lane build of that width bit for bit too; the lane
    build calls variants of at most `width` lanes (the processor's, compiled.native_lanes).
    """
    if lanes == 1:
        if vmath != "libmvec":
            return "typedef double V;\n"
        lines = ["typedef double V;", f"typedef double VH __attribute__((vector_size({8 * width})));"]
        for f, args in _LIBMVEC_FNS.items():
            sym = f"_ZGV{LIBMVEC[width]}N{width}{args}_{f}"
            lines.append(f"extern VH {sym}({', '.join(['VH'] * len(args))});")
            params = ", ".join(f"double {c}" for c in "ab"[: len(args)])
            fill = " ".join(f"VH {c}h; int i{c}; for (i{c} = 0; i{c} < {width}; ++i{c}) {c}h[i{c}] = {c};" for c in "ab"[: len(args)])
            lines.append(f"static inline double wmr_s_{f}({params}) {{ {fill} return {sym}({', '.join(c + 'h' for c in 'ab'[: len(args)])})[0]; }}")
        return "\n".join(lines) + "\n"
    ones = ", ".join(["1.0"] * lanes)
    mask = ", ".join(["0x7fffffffffffffffLL"] * lanes)
    fns = sorted(set(_UNARY_LIBM.values()))
    lines = [
        f"#define WMR_LANES {lanes}",
        f"typedef double V __attribute__((vector_size({8 * lanes})));",
        f"typedef long long VI __attribute__((vector_size({8 * lanes})));",
        f"static const V WMR_ONE = {{{ones}}};",
        f"static const VI WMR_ABS_MASK = {{{mask}}};",
        "/* A comparison gives all-ones or zero lanes: keep 1.0 where it holds. */",
        "#define WMR_TRUTH(m) ((V)((VI)(m) & (VI)WMR_ONE))",
        "#define WMR_SELECT(m, a, b) ((V)(((VI)(m) & (VI)(a)) | (~(VI)(m) & (VI)(b))))",
        "static inline V wmr_bc(double s) { V r; int l; for (l = 0; l < WMR_LANES; ++l) r[l] = s; return r; }",
    ]
    vector = _LIBMVEC_FNS if vmath == "libmvec" else {}
    # The widest variant that divides the lanes and that this processor runs (`width`: a
    # machine without AVX-512 has no 8-lane variant, and calling it is an illegal instruction).
    width = max((w for w in LIBMVEC if lanes % w == 0 and w <= width), default=0)
    if vector and not width:
        raise ValueError(f"libmvec has no variants for {lanes} lanes (a multiple of {sorted(LIBMVEC)})")
    if vector:
        lines.append(f"typedef double VH __attribute__((vector_size({8 * width})));")
    for f, args in vector.items():
        # Wider than the widest variant: the vector in pieces of `width` lanes.
        sym = f"_ZGV{LIBMVEC[width]}N{width}{args}_{f}"
        lines.append(f"extern VH {sym}({', '.join(['VH'] * len(args))});")
        params = ", ".join(f"V {c}" for c in "ab"[: len(args)])
        decl = " ".join(f"VH {c}h;" for c in "ab"[: len(args)])
        loads = " ".join(f"memcpy(&{c}h, (const double *)&{c} + i, sizeof {c}h);" for c in "ab"[: len(args)])
        call = ", ".join(f"{c}h" for c in "ab"[: len(args)])
        lines.append(f"static inline V wmr_v_{f}({params}) {{ V r; int i; for (i = 0; i < {lanes}; i += {width}) {{ {decl} VH rh; "
                     f"{loads} rh = {sym}({call}); memcpy((double *)&r + i, &rh, sizeof rh); }} return r; }}")
    for f in fns:
        if f in vector:
            continue
        lines.append(f"static inline V wmr_v_{f}(V a) {{ V r; int l; for (l = 0; l < WMR_LANES; ++l) r[l] = {f}(a[l]); return r; }}")
    for f in sorted(set(_BINARY_LIBM.values())):
        if f in vector:
            continue
        lines.append(f"static inline V wmr_v_{f}(V a, V b) {{ V r; int l; for (l = 0; l < WMR_LANES; ++l) r[l] = {f}(a[l], b[l]); return r; }}")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Emitted:
    """The C of one function: its body and how many instructions of each kind it has."""

    code: str
    n_lane: int  # instructions evaluated per lane
    n_shared: int  # instructions evaluated once for all lanes


def _denominator_uses(f: ca.Function) -> dict[str, int]:
    """How many divisions divide by each value (named by the instruction that made it)."""
    slot: dict[int, str] = {}
    uses: dict[str, int] = {}
    for k in range(f.n_instructions()):
        op, ins, outs = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_DIV:
            uses[slot[ins[1]]] = uses.get(slot[ins[1]], 0) + 1
        if op != ca.OP_OUTPUT:
            slot[outs[0]] = f"w{k}"
    return uses


def emit_function(f: ca.Function, name: str, lanes: int, shared: frozenset[int] = frozenset(),
                  vmath: str = "libm") -> Emitted:
    """`static void NAME(const V *in0, ..., V *out0, ...)`: the SX algorithm of f on lanes.

    Input i is a pointer to f.nnz_in(i) values of type V, except a shared input,
    which is a pointer to doubles (the same for every lane). Outputs are V. With
    vmath "libmvec" the scalar build's per-lane elementary functions are prelude's
    wmr_s_* (the vector variant on a broadcast value); shared values always use libm.
    """
    if not f.is_a("SXFunction"):
        f = f.expand()
    vec = lanes > 1
    if vec:
        expr = _vector_expr
    elif vmath == "libmvec":
        def expr(op: int, a: str, b: str) -> str:
            name_ = _UNARY_LIBM.get(op) or _BINARY_LIBM.get(op)
            if name_ in _LIBMVEC_FNS:
                return f"wmr_s_{name_}({a})" if op in _UNARY_LIBM else f"wmr_s_{name_}({a}, {b})"
            return _scalar_expr(op, a, b)
    else:
        expr = _scalar_expr
    slot: dict[int, tuple[str, bool]] = {}  # work slot -> (variable, is_lane)
    bcast: dict[str, str] = {}
    body: list[str] = []
    n_lane = n_shared = 0

    def lane_value(var: str, is_lane: bool) -> str:
        if is_lane or not vec:
            return var
        if var not in bcast:
            bcast[var] = f"b{var}"
            body.append(f"  const V b{var} = wmr_bc({var});")
        return bcast[var]

    # Divisions by one denominator become one reciprocal and products: a vector division
    # costs 16 cycles of throughput, and the plant's M^-1 divides 115 times by 26 values.
    den_uses = _denominator_uses(f)
    recip: dict[str, str] = {}
    for k in range(f.n_instructions()):
        op, ins, outs = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        var = f"w{k}"
        if op == ca.OP_CONST:
            body.append(f"  const double {var} = {float(f.instruction_constant(k))!r};")
            slot[outs[0]] = (var, False)
        elif op == ca.OP_INPUT:
            i, nz = ins
            is_lane = i not in shared
            body.append(f"  const {'V' if is_lane else 'double'} {var} = in{i}[{nz}];")
            slot[outs[0]] = (var, is_lane)
        elif op == ca.OP_OUTPUT:
            src, is_lane = slot[ins[0]]
            body.append(f"  out{outs[0]}[{outs[1]}] = {lane_value(src, is_lane)};")
        else:
            args = [slot[w] for w in ins]
            if op == ca.OP_DIV and den_uses.get(args[1][0], 0) > 1:
                den, den_lane = args[1]
                if den not in recip:
                    recip[den] = f"r{den}"
                    typ = "V" if den_lane and vec else "double"
                    body.append(f"  const {typ} r{den} = {(_vector_expr if den_lane and vec else _scalar_expr)(ca.OP_INV, den, den)};")
                op, args = ca.OP_MUL, [args[0], (recip[den], den_lane)]
            is_lane = any(lane for _, lane in args)
            if is_lane:
                a, b = (lane_value(v, lane) for v, lane in (args + args)[:2])
                code, n_lane = expr(op, a, b), n_lane + 1
            else:
                a, b = (v for v, _ in (args + args)[:2])
                code, n_shared = _scalar_expr(op, a, b), n_shared + 1
            body.append(f"  const {'V' if is_lane and vec else 'double'} {var} = {code};")
            slot[outs[0]] = (var, is_lane)
    params = [f"const {'double' if i in shared else 'V'} *restrict in{i}" for i in range(f.n_in())]
    params += [f"V *restrict out{j}" for j in range(f.n_out())]
    head = f"static void {name}({', '.join(params)})\n{{"
    return Emitted("\n".join([head, *body, "}"]) + "\n", n_lane, n_shared)
