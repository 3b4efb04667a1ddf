"""The control laws of Section 3, one equation per function, on CasADi SX.

Every function takes and returns CasADi expressions, so the same code builds
the continuous-time controller, the sampled step and the C export. Signs are
taken from the Lyapunov proof (24)-(27); docs/DECISIONS.md gives the argument.
"""
from __future__ import annotations

import casadi as ca

# A floor under squared norms: keeps sqrt differentiable at 0 (no 0 * inf) and
# is representable in float32.
_NORM_FLOOR_SQ = 1e-30
# Only guards an exact zero determinant in the unguarded inverse.
_DET_FLOOR = 1e-12


def _off(value) -> bool:
    """Whether a bound or rate given as a number turns its term off (<= 0). A symbol (a run-time
    knob, controller/knobs.py) keeps the term: its value is checked to be positive at run time."""
    return not isinstance(value, (ca.SX, ca.MX)) and value <= 0


def _floor(value, low: float):
    """max(value, low), for a number or a symbol."""
    return ca.fmax(value, low) if isinstance(value, (ca.SX, ca.MX)) else max(value, low)


def rotation(theta: ca.SX) -> ca.SX:
    """R(theta) of (11): world-frame vectors to the body frame M-XY."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(c, s), ca.horzcat(-s, c))


def safe_norm(x: ca.SX) -> ca.SX:
    """Euclidean norm whose derivative is finite everywhere."""
    return ca.sqrt(ca.fmax(ca.dot(x, x), _NORM_FLOOR_SQ))


def body_frame_target(pose: ca.SX, p_D: ca.SX) -> ca.SX:
    """zeta of (11): the target D in the body frame M-XY."""
    return ca.mtimes(rotation(pose[2]), p_D - pose[:2])


def tracking_error(zeta: ca.SX, c: float) -> ca.SX:
    """e = zeta - zeta_d of (13), with zeta_d = [c, 0]."""
    return zeta - ca.vertcat(c, 0)


def robust_direction(x: ca.SX, layer) -> ca.SX:
    """x/|x| outside a boundary layer and x/layer inside it: (36) for e, (37) for s.

    With layer = 0 this is the discontinuous x/|x| of (14) and (19).
    """
    return x / ca.fmax(safe_norm(x), layer)


def sampled_layer(layer: float, gain: ca.SX, gain_cap: ca.SX | None) -> ca.SX:
    """The boundary layer of (37) widened so that gain/layer never exceeds gain_cap.

    Inside the layer the robust term gamma_hat s/layer is linear with slope
    gamma_hat/layer; a zero-order-hold loop with that slope is stable only while
    dt * slope / lambda_min(M) < 2 (docs/DECISIONS.md, "layers sized to the sample rate"). gain_cap = None keeps (37).
    """
    if gain_cap is None:
        return layer
    return ca.fmax(layer, gain / gain_cap)


def dead_zone_norm(x: ca.SX, layer) -> ca.SX:
    """max(|x| - layer, 0): the distance of x to its boundary layer (Slotine's s_Delta)."""
    return ca.fmax(safe_norm(x) - layer, 0)


def invert_h(h: ca.SX, det_h: ca.SX, guard: str, mu: float) -> ca.SX:
    """h^{-1} of (14), or its damped least-squares form near zeta_1 = 0 (Remark 2).

    det_h is the closed form -zeta_1 r^2/(2b) from the derivation: computing it
    as h11 h22 - h12 h21 cancels catastrophically in float32 when |zeta| is large.

    guard = "none": the exact inverse adj(h)/det(h); only an exactly zero
    determinant is floored. guard = "damped": h^T (h h^T + mu^2 I)^{-1}, which
    equals h^{-1} for mu = 0 and stays bounded as det(h) -> 0. For 2x2,
    det(h h^T + mu^2 I) = det(h)^2 + mu^2 |h|_F^2 + mu^4, a sum of positive terms.
    """
    if guard == "damped":
        A = ca.mtimes(h, h.T) + mu**2 * ca.SX.eye(2)
        det_A = det_h**2 + mu**2 * ca.sumsqr(h) + mu**4
        return ca.mtimes(h.T, _adjugate(A)) / det_A
    floored = ca.if_else(det_h >= 0, 1, -1) * ca.fmax(ca.fabs(det_h), _DET_FLOOR)
    return _adjugate(h) / floored


def _adjugate(m: ca.SX) -> ca.SX:
    return ca.vertcat(ca.horzcat(m[1, 1], -m[0, 1]), ca.horzcat(-m[1, 0], m[0, 0]))


def bound_wheel_speeds(v_d: ca.SX, v_max: float) -> ca.SX:
    """Scale v_d so that no wheel exceeds v_max, keeping the ratio (the path curvature)."""
    return v_d / wheel_speed_excess(v_d, v_max)


def wheel_speed_excess(v_d: ca.SX, v_max: float) -> ca.SX:
    """max(1, max_i |v_d,i| / v_max): above 1 exactly when the bound v_max is active."""
    if v_max <= 0:
        return ca.SX(1)
    peak = ca.fmax(ca.fabs(v_d[0]), ca.fabs(v_d[1]))
    return ca.fmax(1, peak / v_max)


def conditional_integration_weight(e: ca.SX, psi: float, excess: ca.SX, s: ca.SX, s_layer: float) -> ca.SX:
    """The weight of the slip estimate's integration, in [0, 1] (docs/DECISIONS.md, "integral slip estimate").

    e measures the slip term chi only where (16) holds: with v_d as (14) asks
    (v_max not active) and the wheels following it (s small). Elsewhere e is the
    transient or the dynamic loop's lag, and integrating it would wind chi_hat up.
    Full weight for |e| <= psi/2, v_d at most v_max and |s| <= s_layer; zero for
    |e| >= psi, v_d 10 % over v_max or |s| >= 2 s_layer; linear in between, so
    chi_hat' is continuous and a rounding never flips a switch.
    """
    in_layer = ca.fmin(1, ca.fmax(0, 2 - 2 * safe_norm(e) / _floor(psi, 1e-9)))
    unsaturated = ca.fmin(1, ca.fmax(0, 1 - 10 * (excess - 1)))
    tracking = ca.fmin(1, ca.fmax(0, 2 - safe_norm(s) / _floor(s_layer, 1e-9)))
    return in_layer * unsaturated * tracking


def kinematic_law(
    e: ca.SX, h_inv: ca.SX, R: ca.SX, pdot_D: ca.SX, Lambda: ca.SX, Gamma_hat: ca.SX, psi: float,
    chi_hat: ca.SX | None = None,
) -> ca.SX:
    """v_d of (14), with the boundary layer of (36) when psi > 0.

    chi_hat, when given, is an estimate of the slip term chi of (12) and is
    cancelled like the reference velocity (docs/DECISIONS.md, "integral slip estimate").
    """
    u = -ca.mtimes(Lambda, e) - ca.mtimes(R, pdot_D) - Gamma_hat * robust_direction(e, psi)
    if chi_hat is not None:
        u = u - chi_hat
    return ca.mtimes(h_inv, u)


def adaptation_norm(x: ca.SX, layer, dead_zone: bool) -> ca.SX:
    """What (15) and (20) integrate: |x|, or with a dead zone its distance to the layer (DECISIONS: dead zone and projection)."""
    return dead_zone_norm(x, layer) if dead_zone else safe_norm(x)


def kinematic_gain_rate(e: ca.SX, H: float, psi: float = 0.0, dead_zone: bool = False) -> ca.SX:
    """d/dt Gamma_hat = H |e| of (15); with the dead zone, H max(|e| - psi, 0)."""
    return H * adaptation_norm(e, psi, dead_zone)


def world_frame_law(pose: ca.SX, p_D: ca.SX, pdot_D: ca.SX, Lambda: ca.SX, c: float, r: float, b: float) -> ca.SX:
    """World-frame tracking of P (the [32] baseline; its paper is unavailable).

    P = M + c [cos, sin] moves as p_P' = J [vartheta, omega] with
    J = [[cos, -c sin], [sin, c cos]], det J = c != 0. The law
    [vartheta, omega] = J^{-1}(p_D' - Lambda (p_P - p_D)) makes the no-slip error
    decay as e' = -Lambda e; the wheel map of (1)-(2) turns it into v_d. It knows
    nothing of slip and has no robust term.
    """
    th = pose[2]
    c_, s_ = ca.cos(th), ca.sin(th)
    p_P = pose[:2] + c * ca.vertcat(c_, s_)
    J_inv = ca.vertcat(ca.horzcat(c_, s_), ca.horzcat(-s_ / c, c_ / c))
    speeds = ca.mtimes(J_inv, pdot_D - ca.mtimes(Lambda, p_P - p_D))
    return ca.vertcat(speeds[0] + b * speeds[1], speeds[0] - b * speeds[1]) / r


def inertia_damping(s: ca.SX, M: ca.DM, rate: float, torque_max: float) -> ca.SX:
    """-w_d M s, scaled down to norm torque_max when larger (DECISIONS: gains for real sensors); torque_max = 0: no bound.

    With the nominal inertia M of (5) the dynamic loop gets the same bandwidth w_d in the
    light forward mode (lambda_min(M)) and the heavy turning mode (lambda_max(M)), where a
    diagonal gain gives the latter lambda_max/lambda_min = 5.6 times less. s^T M s > 0 and
    the scale is positive, so the term only adds -w_d c s^T M s <= 0 to V' of (25): the
    proof's bound is kept. The bound keeps it inside the torque budget of a transient.
    """
    d = -rate * ca.mtimes(M, s)
    if _off(torque_max):
        return d
    return d * ca.fmin(1, torque_max / safe_norm(d))


def fractional_sign(s: ca.SX, alpha: float) -> ca.SX:
    """sgn^alpha(s) = [|s_1|^alpha sign(s_1), |s_2|^alpha sign(s_2)] of (19)."""
    return ca.fabs(s) ** alpha * ca.sign(s)


def fractional_feedback(s: ca.SX, K: ca.DM, alpha: float, gain_cap: ca.SX | None) -> ca.SX:
    """K sgn^alpha(s) of (19), with its chord gain K|s_i|^(alpha-1) capped at gain_cap.

    The chord gain of |s|^alpha sign(s) grows without bound as s -> 0, so a
    zero-order-hold loop cannot settle: it falls into a period-2 cycle of
    amplitude (K dt / (2 lambda_min(M)))^(1/(1-alpha)). Capping the chord gain
    makes the term linear, gain_cap * s_i, inside |s_i| < (K_i/gain_cap)^(1/(1-alpha)),
    a boundary layer sized to the sample rate (docs/DECISIONS.md, "layers sized to the sample rate").
    gain_cap = None keeps (19).
    """
    power = K * fractional_sign(s, alpha)
    if gain_cap is None:
        return power
    return ca.sign(s) * ca.fmin(ca.fabs(power), gain_cap * ca.fabs(s))


def rbf_activations(
    x: ca.SX, centres: ca.DM, width: float, input_scale: ca.DM, exponent_floor: float = -40.0
) -> ca.SX:
    """sigma = [1, sigma_1..sigma_N] of (6) and (8), on the scaled input x / input_scale.

    (6) as printed has lost its minus sign: sigma_i = exp(-|x - xi_i|^2 / (2 psi_i^2)).

    The exponent is clamped at exponent_floor, so sigma_i >= exp(-40) ~ 4.2e-18: a
    Gaussian that would underflow would otherwise yield subnormal floats (in sigma and
    in the products W^T sigma, Q sigma s^T of (10), (23)), which cost 5-7x a normal
    step on x86. exp(-40) is normal in float32 with 20 decades to spare (FLT_MIN ~
    1.2e-38) for those products. The change to sigma is below 4.3e-18, far below any
    rounding of the bias neuron's 1.

    Centres on one line through the origin, xi_i = t_i u (the packaged design: the
    diagonal), use Pythagoras: with tau = u.x/u.u the projection of x on the line and
    r^2 = |x - tau u|^2 the distance from it, |x - xi_i|^2 = r^2 + u.u (t_i - tau)^2
    exactly, two sums of squares (no cancellation). When the t_i are also evenly spaced,
    sigma_i = max(G g_i, F) with F = exp(floor), G = exp(max(-r^2/(2 psi^2), floor)) and
    g_i = exp(max(-k (t_i - tau)^2, floor)), k = u.u/(2 psi^2), and g follows a product
    recurrence: g_{i+1} / g_i = exp(A_i + B tau) with constants A_i, B. See
    gaussians_on_a_line below; it needs 4 exponentials instead of N.
    """
    import numpy as np  # local: only this function needs it

    def gaussians_on_a_line(tau, r2, t0: float, delta: float, n: int, k: float, width: float, floor: float, clamp: float):
        """sigma_i = exp(max(-r^2/(2 psi^2) - k (t_i - tau)^2, floor)) for t_i = t0 + i delta, by products.

        With a_i = -k (t_i - tau)^2, a_{i+1} - a_i = A_i + B tau, A_i = -k delta (2 t0 + (2i+1) delta),
        B = 2 k delta: one exponential E = exp(B tau) gives every ratio rho_i = exp(A_i) E. Two
        chains, from each end, c_{i+1} = max(c_i rho_i, F) (and leftwards with 1/rho_i), each
        clamped at F = exp(floor) after every product, start from the exact clamped end value.
        Each chain is an upper bound of g_i = exp(max(a_i, floor)) (induction: c_i >= g_i), and
        a chain is exact from the end where it starts as long as it has not climbed from a
        clamped value. a_i is concave in i, so at every neuron the chain that comes downhill,
        or uphill from an unclamped end, is exact: g_i = min(left_i, right_i). (Both ends can be
        clamped only when every neuron is: the caller checks k (span/2)^2 <= -floor.) B tau is clamped
        at +-clamp, which no ratio on the way to an active neuron reaches, so that no product
        is subnormal (c >= F, rho >= exp(-clamp - |A|)) and no NaN arises (c, rho > 0).
        Rounding: at most n - 1 products, a relative error below n ULP.
        """
        F = float(np.exp(floor))
        G = ca.exp(ca.fmax(-r2 / (2 * width**2), floor))
        E = ca.exp(ca.fmin(ca.fmax(2 * k * delta * tau, -clamp), clamp))
        E_inv = 1 / E
        A = [-k * delta * (2 * t0 + (2 * i + 1) * delta) for i in range(n - 1)]
        t_last = t0 + (n - 1) * delta
        left = [ca.exp(ca.fmax(-k * (t0 - tau) ** 2, floor))]
        for i in range(n - 1):
            left.append(ca.fmax(left[-1] * (float(np.exp(A[i])) * E), F))
        right = [ca.exp(ca.fmax(-k * (t_last - tau) ** 2, floor))]
        for i in reversed(range(n - 1)):
            right.append(ca.fmax(right[-1] * (float(np.exp(-A[i])) * E_inv), F))
        right.reverse()
        return [ca.fmax(G * ca.fmin(left[i], right[i]), F) for i in range(n)]

    xs = x / input_scale
    C = np.array(centres, dtype=float)
    n = C.shape[0]
    u = C[int(np.argmax(np.sum(C**2, axis=1)))]
    uu = float(u @ u)
    j = int(np.argmax(np.abs(u)))
    t = C[:, j] / u[j] if uu > 0 else np.zeros(n)
    if n > 1 and t[-1] < t[0]:  # orient the line so that t increases with the index
        u, t = -u, -t
    on_a_line = uu > 0 and np.array_equal(np.outer(t, u), C)
    if on_a_line:
        tau = ca.dot(ca.DM(u), xs) / uu
        r2 = ca.sumsqr(xs - tau * ca.DM(u))
        # Product recurrence along evenly spaced, increasing t_i (a float32 ULP of spacing).
        k = uu / (2 * width**2)
        delta = (t[-1] - t[0]) / (n - 1) if n > 2 else 0.0
        span = max(abs(t[0]), abs(t[-1]))
        # Exponent of the ratio clamp: it must exceed every ratio on a path to an active
        # neuron (|t - tau| <= sqrt(-floor/k) + span), and floor - clamp - |A| must stay
        # well above float32's smallest normal exponent (-87.3).
        ratio_clamp = 30.0
        even = (
            n > 2 and delta > 0 and np.all(np.abs(np.diff(t) - delta) <= 1e-12 * (t[-1] - t[0]))
            and 2 * k * delta * (np.sqrt(-exponent_floor / k) + span) <= ratio_clamp
            and k * ((t[-1] - t[0]) / 2) ** 2 <= -exponent_floor  # both ends clamped => all clamped
            and exponent_floor >= -43.0
        )
        if even:
            return ca.vertcat(1, *gaussians_on_a_line(tau, r2, t[0], delta, n, k, width, exponent_floor, ratio_clamp))
        dist2 = [r2 + uu * (float(t[i]) - tau) ** 2 for i in range(n)]
    else:
        dist2 = [ca.sumsqr(xs - ca.DM(C[i]).reshape((-1, 1))) for i in range(n)]
    acts = [ca.exp(ca.fmax(-d / (2 * width**2), exponent_floor)) for d in dist2]
    return ca.vertcat(1, *acts)


def rbf_output(W_hat: ca.SX, sigma: ca.SX) -> ca.SX:
    """f_hat = W_hat^T sigma of (10)."""
    return ca.mtimes(W_hat.T, sigma)


def dynamic_law(
    s: ca.SX, f_hat: ca.SX, gamma_hat: ca.SX, K: ca.SX, alpha: float, kappa, linear: bool,
    gain_cap: ca.SX | None = None,
) -> ca.SX:
    """tau of (19), with the boundary layer of (37) when kappa > 0.

    linear=True is the [11] variant of Remark 3: -K s in place of -K sgn^alpha(s).
    gain_cap bounds the chord gain of the fractional term (see fractional_feedback);
    kappa may then be the sampled layer of sampled_layer().
    """
    feedback = ca.mtimes(K, s) if linear else fractional_feedback(s, ca.diag(K), alpha, gain_cap)
    return -feedback - f_hat - gamma_hat * robust_direction(s, kappa)


def weight_rate(sigma: ca.SX, s: ca.SX, Q: float, sign: int) -> ca.SX:
    """d/dt W_hat = sign * Q sigma s^T: (23) with Q = Q I of size (N+1) x (N+1).

    sign = +1 is what the proof needs: with tau = -W_hat^T sigma + ..., (21) reads
    M s' = ... + W_tilde^T sigma, and d/dt 1/2 tr(W_tilde^T Q^-1 W_tilde) =
    -tr(W_tilde^T Q^-1 W_hat') cancels s^T W_tilde^T sigma = tr(W_tilde^T sigma s^T)
    only for W_hat' = +Q sigma s^T. The printed (23) has -Q.
    """
    return sign * Q * ca.mtimes(sigma, s.T)


def projected_gain_increment(gain: ca.SX, increment: ca.SX, gain_max: float) -> ca.SX:
    """The Euler increment of a robust gain, (15) or (20), projected onto gain <= gain_max.

    Written as an increment, min(increment, gain_max - gain), so that the sum
    gain + increment can be carried out with a compensated sum in float32 C.
    gain_max = 0 leaves the increment alone. Projection keeps the proof: with the
    true bound (Gamma of Assumption 4, Upsilon of (22)) below gain_max, stopping
    the growth at gain_max only removes a term of sign -gain_tilde * rate <= 0 from V'.
    """
    if _off(gain_max):
        return increment
    return ca.fmin(increment, gain_max - gain)


def projected_ball_increment(W: ca.SX, increment: ca.SX, W_max: float) -> ca.SX:
    """The Euler increment of W_hat of (23) (or of chi_hat), projected onto the ball |W|_F <= W_max.

    For W_hat, W_max is the known bound W_M of Assumption 1; for chi_hat, the
    bound Gamma of Assumption 4. The result is W' - W with
    W' = (W + dW) min(1, W_max/|W + dW|_F), written so that it is exactly dW
    whenever the ball is not left.
    """
    if _off(W_max):
        return increment
    nxt = W + increment
    scale = ca.fmin(1, W_max / safe_norm(ca.vec(nxt)))
    return increment * scale + W * (scale - 1)
