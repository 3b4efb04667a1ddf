"""C export of the sampled controller step: CasADi's code plus a small designed API.

Files (under c/ of the output directory):
  wmr_step_double.c, wmr_step_float.c   CasADi's code of `wmr_step`, one per precision
  wmr_controller.h, wmr_controller.c    the API: state struct, init, step (no heap, reentrant)
  main.c, Makefile                      a host example; `make arm` cross-compiles for Cortex-M4F

The float variant is CasADi's code with every math call and literal made
single precision, so that it compiles under -Wdouble-promotion -Wfloat-conversion.
"""
from __future__ import annotations

import re
from collections.abc import Mapping

import casadi as ca

from wmr_codegen.controller.core import DIAG_NAMES, N_DIAG, Controller

STEP_NAMES = {"double": "wmr_step_d", "float": "wmr_step_f"}
SOURCES = {"double": "wmr_step_double.c", "float": "wmr_step_float.c"}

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


def step_source(controller: Controller, precision: str, banner: str) -> str:
    """CasADi's C code of the step for one precision, with wmr-codegen's banner."""
    f = _renamed(controller.step, STEP_NAMES[precision])
    opts = {"with_header": False, "casadi_int": "int", "with_export": False,
            "casadi_real": "float" if precision == "float" else "double"}
    cg = ca.CodeGenerator(SOURCES[precision][:-2], opts)
    cg.add(f)
    code = _silence_unused(cg.dump())
    if precision == "float":
        code = to_single_precision(code)
    return banner + code


def _c_banner(lines: list[str]) -> str:
    return "/*\n" + "".join(f" * {line}".rstrip() + "\n" for line in lines) + " */\n"


def _c_literal_array(values) -> str:
    rows = []
    vals = [f"{float(v):.17e}" for v in values]
    for i in range(0, len(vals), 3):
        rows.append("    " + ", ".join(f"WMR_LIT({v})" for v in vals[i : i + 3]))
    return ",\n".join(rows)


def header_source(controller: Controller, banner_lines: list[str]) -> str:
    f = controller.step
    ops = arithmetic_operation_count(f)
    diag_doc = ", ".join(f"{i}: {n}" for i, n in enumerate(DIAG_NAMES))
    lines = banner_lines + [
        f"Operation count of one step: {ops} arithmetic operations ({f.n_instructions()} CasADi instructions).",
        "",
        "Build with wmr_step_double.c, or with -DWMR_USE_FLOAT and wmr_step_float.c (single",
        "precision throughout). Nothing is allocated: all memory is in wmr_controller_state,",
        "which the caller owns; there is no global state, so several controllers may coexist.",
    ]
    return _c_banner(lines) + f"""#ifndef WMR_CONTROLLER_H
#define WMR_CONTROLLER_H

#ifdef __cplusplus
extern "C" {{
#endif

#ifdef WMR_USE_FLOAT
typedef float wmr_real;
#else
typedef double wmr_real;
#endif

#define WMR_MEM_SIZE {controller.n_mem}
#define WMR_DIAG_SIZE {N_DIAG} /* {diag_doc} */
#define WMR_OP_COUNT {ops}
#define WMR_SZ_ARG {f.sz_arg()}
#define WMR_SZ_RES {f.sz_res()}
#define WMR_SZ_IW {max(f.sz_iw(), 1)}
#define WMR_SZ_W {max(f.sz_w(), 1)}

/* Measured pose of the axle midpoint M and wheel speeds (rad/s). */
typedef struct {{
    wmr_real x_M, y_M, theta, phidot_R, phidot_L;
}} wmr_meas;

/* Target D: position (m) and velocity (m/s) in the world frame. */
typedef struct {{
    wmr_real x_D, y_D, xdot_D, ydot_D;
}} wmr_ref;

/* Controller memory: mem = [Gamma_hat, gamma_hat, W_hat (column-major, {controller.config.n_sigma}x2),
 * previous reference velocity (2), started flag]; the rest is scratch. */
typedef struct {{
    wmr_real mem[WMR_MEM_SIZE];
    wmr_real mem_next[WMR_MEM_SIZE];
    wmr_real w[WMR_SZ_W];
    int iw[WMR_SZ_IW];
    const wmr_real* arg[WMR_SZ_ARG];
    wmr_real* res[WMR_SZ_RES];
}} wmr_controller_state;

/* Set the adaptive gains and network weights to their initial values. */
void wmr_controller_init(wmr_controller_state* state);

/* One sample: torques tau_out = [tau_R, tau_L] (N m) and the adaptive update over dt (s).
 * Returns 0 on success. */
int wmr_controller_step(wmr_controller_state* state, const wmr_meas* meas, const wmr_ref* ref,
                        wmr_real dt, wmr_real tau_out[2]);

/* The same, also writing the diagnostics (see WMR_DIAG_SIZE) when diag_out is not NULL. */
int wmr_controller_step_diag(wmr_controller_state* state, const wmr_meas* meas, const wmr_ref* ref,
                             wmr_real dt, wmr_real tau_out[2], wmr_real* diag_out);

/* sizeof(wmr_real) this library was built with: 8 (double) or 4 (float). */
int wmr_controller_real_size(void);

/* SHA-256 of the parameters and configuration that generated this code. */
const char* wmr_controller_inputs_hash(void);

#ifdef __cplusplus
}}
#endif

#endif /* WMR_CONTROLLER_H */
"""


def api_source(controller: Controller, banner_lines: list[str], digest: str) -> str:
    return _c_banner(banner_lines) + f"""#include "wmr_controller.h"

#ifdef WMR_USE_FLOAT
#define WMR_STEP {STEP_NAMES["float"]}
#define WMR_LIT(x) x##f
#else
#define WMR_STEP {STEP_NAMES["double"]}
#define WMR_LIT(x) x
#endif

/* The CasADi kernel (wmr_step_double.c or wmr_step_float.c). */
int WMR_STEP(const wmr_real** arg, wmr_real** res, int* iw, wmr_real* w, int mem);

static const wmr_real wmr_mem0[WMR_MEM_SIZE] = {{
{_c_literal_array(controller.mem0)}
}};

void wmr_controller_init(wmr_controller_state* state) {{
    int i;
    for (i = 0; i < WMR_MEM_SIZE; ++i) {{
        state->mem[i] = wmr_mem0[i];
    }}
}}

int wmr_controller_step_diag(wmr_controller_state* state, const wmr_meas* meas, const wmr_ref* ref,
                             wmr_real dt, wmr_real tau_out[2], wmr_real* diag_out) {{
    wmr_real meas_v[5];
    wmr_real ref_v[4];
    int i, status;
    meas_v[0] = meas->x_M; meas_v[1] = meas->y_M; meas_v[2] = meas->theta;
    meas_v[3] = meas->phidot_R; meas_v[4] = meas->phidot_L;
    ref_v[0] = ref->x_D; ref_v[1] = ref->y_D; ref_v[2] = ref->xdot_D; ref_v[3] = ref->ydot_D;
    state->arg[0] = meas_v;
    state->arg[1] = ref_v;
    state->arg[2] = state->mem;
    state->arg[3] = &dt;
    state->res[0] = tau_out;
    state->res[1] = state->mem_next;
    state->res[2] = diag_out;
    status = WMR_STEP(state->arg, state->res, state->iw, state->w, 0);
    if (status == 0) {{
        for (i = 0; i < WMR_MEM_SIZE; ++i) {{
            state->mem[i] = state->mem_next[i];
        }}
    }}
    return status;
}}

int wmr_controller_step(wmr_controller_state* state, const wmr_meas* meas, const wmr_ref* ref,
                        wmr_real dt, wmr_real tau_out[2]) {{
    return wmr_controller_step_diag(state, meas, ref, dt, tau_out, 0);
}}

int wmr_controller_real_size(void) {{
    return (int)sizeof(wmr_real);
}}

const char* wmr_controller_inputs_hash(void) {{
    return "{digest}";
}}
"""


MAIN_C = """/* Host example: drive the generated controller against a crude wheel model.
 * Build: make && ./example   (or ./example_float). Not part of the firmware. */
#include <math.h>
#include <stdio.h>

#include "wmr_controller.h"

int main(void) {
    wmr_controller_state ctl; /* caller-owned: put it where your firmware wants */
    wmr_meas meas = {0};
    wmr_ref ref = {0};
    wmr_real tau[2];
    const wmr_real dt = (wmr_real)0.001;
    const wmr_real inertia = (wmr_real)1.3; /* roughly M_11 of Table 1 */
    int k;
    wmr_controller_init(&ctl);
    for (k = 0; k < 2000; ++k) {
        const wmr_real t = (wmr_real)k * dt;
        wmr_real speed;
        ref.x_D = (wmr_real)4.0 + (wmr_real)0.4 * t; /* the line (32) */
        ref.y_D = (wmr_real)-0.5 + (wmr_real)0.3 * t;
        ref.xdot_D = (wmr_real)0.4;
        ref.ydot_D = (wmr_real)0.3;
        if (wmr_controller_step(&ctl, &meas, &ref, dt, tau) != 0) {
            return 1;
        }
        /* A crude plant: each wheel is an inertia, the pose follows the no-slip kinematics. */
        meas.phidot_R += dt * tau[0] / inertia;
        meas.phidot_L += dt * tau[1] / inertia;
        speed = (wmr_real)0.075 * (meas.phidot_R + meas.phidot_L);
        meas.x_M += dt * speed * (wmr_real)cos((double)meas.theta);
        meas.y_M += dt * speed * (wmr_real)sin((double)meas.theta);
        meas.theta += dt * (wmr_real)0.25 * (meas.phidot_R - meas.phidot_L);
        if (k % 500 == 0) {
            printf("t=%5.3f  tau=[%9.4f %9.4f]\\n", (double)t, (double)tau[0], (double)tau[1]);
        }
    }
    printf("real size %d, inputs %s\\n", wmr_controller_real_size(), wmr_controller_inputs_hash());
    return 0;
}
"""

MAKEFILE = """# Generated by wmr-codegen. `make` builds the host examples; `make arm` cross-compiles the
# controller for a Cortex-M4F (arm-none-eabi-gcc, Debian package gcc-arm-none-eabi).
CC = cc
CFLAGS = -std=c99 -O2 -Wall -Wextra -Werror -pedantic
FLOAT_FLAGS = -DWMR_USE_FLOAT -Wdouble-promotion -Wfloat-conversion
ARM_CC = arm-none-eabi-gcc
ARM_SIZE = arm-none-eabi-size
ARM_FLAGS = -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -ffunction-sections -fdata-sections
HEADERS = wmr_controller.h

all: example example_float

example: main.c wmr_controller.c wmr_step_double.c $(HEADERS)
\t$(CC) $(CFLAGS) -o $@ main.c wmr_controller.c wmr_step_double.c -lm

example_float: main.c wmr_controller.c wmr_step_float.c $(HEADERS)
\t$(CC) $(CFLAGS) $(FLOAT_FLAGS) -o $@ main.c wmr_controller.c wmr_step_float.c -lm

arm: arm_wmr_controller.o arm_wmr_step_float.o
\t$(ARM_SIZE) -t arm_wmr_controller.o arm_wmr_step_float.o

arm_wmr_controller.o: wmr_controller.c $(HEADERS)
\t$(ARM_CC) $(CFLAGS) $(FLOAT_FLAGS) $(ARM_FLAGS) -c -o $@ wmr_controller.c

arm_wmr_step_float.o: wmr_step_float.c
\t$(ARM_CC) $(CFLAGS) $(FLOAT_FLAGS) $(ARM_FLAGS) -c -o $@ wmr_step_float.c

clean:
\trm -f example example_float *.o

.PHONY: all arm clean
"""


def render_c(controller: Controller, banner_lines: list[str], digest: str) -> dict[str, bytes]:
    """All C files, keyed by their path under the output directory."""
    banner = _c_banner(banner_lines)
    files = {
        "c/wmr_controller.h": header_source(controller, banner_lines),
        "c/wmr_controller.c": api_source(controller, banner_lines, digest),
        "c/main.c": MAIN_C,
        "c/Makefile": MAKEFILE,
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
