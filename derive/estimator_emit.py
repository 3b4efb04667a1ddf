"""generated/estimator_functions.py: the two EKFs of derive/estimator.py as a CasADi builder.

The module has the shapes of model_functions.py (see derive/emit.py): constant
assignments of the parameters r and b, `ca.SX.sym` inputs read by index, sympy.cse
assignments of arithmetic and `ca.*` calls, and one `ca.Function` per function, so
that it loads without SymPy and without executing its text
(wmr_codegen/estimator/reader.py).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import sympy as sp

from derive import estimator as E
from derive import symbols as S
from derive.emit import builder_module_source, function_lines
from derive.kinematics import SlipKinematics

# The robot parameters the estimators use, kept as the model's values.
USED_PARAMETERS = ("b", "r")
# The inputs that carry the sensor noise of the twist measurement of the generic filter.
TWIST_NOISE = sp.Matrix([E.sigma_enc, E.N_g])

Spec = tuple[str, list, list, str]


def _update_specs(ekf: E.DiscreteEKF) -> list[Spec]:
    specs = []
    for meas in ekf.measurements:
        d = E.update(ekf, meas)
        specs.append(
            (
                f"{ekf.prefix}_{meas.name}",
                [("xi", list(ekf.state)), ("P", d["P"]), ("z", list(meas.z)), ("R", d["R"])],
                [("xi_next", d["xi"]), ("P_next", d["P_next"]), ("innovation", d["innovation"]), ("S", d["S"])],
                f"Update by the {meas.doc}: Joseph form, symmetrised; P and R are read in their upper triangle.",
            )
        )
    return specs


def _twist_spec(kin: SlipKinematics) -> Spec:
    """The generic filter's twist measurement from the raw sensors, by (1)-(2) without slip.

    z = [r (dphi_R + dphi_L) / (2 dt), omega_g]; R maps the encoder and gyro noise of the
    slip-aware filter's Q through dz/du, so that both filters see the same sensors.
    """
    v = sp.Matrix([E.dphi_R, E.dphi_L]) / E.dt
    no_slip = {S.s_R: 0, S.s_L: 0, S.s_eta: 0, S.v_R: v[0], S.v_L: v[1]}
    forward = kin.forward_speed.subs(no_slip)
    z = sp.Matrix([sp.expand(forward), E.omega_g])
    J = z.jacobian(E.U)
    R = J * sp.diag(E.sigma_enc**2, E.sigma_enc**2, E.N_g**2 / E.dt) * J.T
    return (
        "cv_twist",
        [("u", list(E.U)), ("noise", list(TWIST_NOISE)), ("dt", [E.dt])],
        [("z", z), ("R", R.applyfunc(sp.expand))],
        "Twist [v, omega] for the generic filter from u = [dphi_R, dphi_L, omega_g] by (1) without slip, and its R.",
    )


def function_specs(kin: SlipKinematics) -> list[Spec]:
    """The emitted functions, slip-aware ('ekf_*') first, then the generic ones ('cv_*')."""
    ekf, cv = E.slip_ekf(kin), E.constant_velocity_ekf()
    specs: list[Spec] = []
    P, xi_next, P_next = E.predict(ekf)
    specs.append(
        (
            "ekf_model",
            [("xi", list(ekf.state)), ("u", list(ekf.inputs)), ("q_params", list(ekf.q_params)), ("dt", [E.dt])],
            [("xi_next", ekf.f), ("F", ekf.F), ("G", ekf.G), ("Q", ekf.Q)],
            "Slip-aware motion model over dt by (1)-(3): f, F = df/dxi, G = df/du and the process noise Q.",
        )
    )
    specs.append(
        (
            "ekf_predict",
            [("xi", list(ekf.state)), ("P", P), ("u", list(ekf.inputs)), ("q_params", list(ekf.q_params)), ("dt", [E.dt])],
            [("xi_next", xi_next), ("P_next", P_next)],
            "Slip-aware prediction: xi+ = f(xi, u), P+ = F P F^T + G Q_u G^T + Q_rw (upper triangle of P read).",
        )
    )
    specs += _update_specs(ekf)
    P, xi_next, P_next = E.predict(cv)
    specs.append(
        (
            "cv_model",
            [("xi", list(cv.state)), ("q_params", list(cv.q_params)), ("dt", [E.dt])],
            [("xi_next", cv.f), ("F", cv.F), ("Q", cv.Q)],
            "Generic constant-velocity model over dt (robot_localization's Ekf::predict in the plane).",
        )
    )
    specs.append(
        (
            "cv_predict",
            [("xi", list(cv.state)), ("P", P), ("q_params", list(cv.q_params)), ("dt", [E.dt])],
            [("xi_next", xi_next), ("P_next", P_next)],
            "Generic prediction: xi+ = f(xi), P+ = F P F^T + dt diag(q_params) (upper triangle of P read).",
        )
    )
    specs.append(_twist_spec(kin))
    specs += _update_specs(cv)
    return specs


def estimator_module_source(kin: SlipKinematics, params: Mapping[str, float], header_lines: Sequence[str]) -> str:
    """Python source of generated/estimator_functions.py for these parameters."""
    body = [line for name, ins, outs, doc in function_specs(kin) for line in function_lines(name, ins, outs, doc)]
    return builder_module_source(header_lines, params, USED_PARAMETERS, body, "estimator functions")
