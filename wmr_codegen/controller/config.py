"""Controller configuration (gains, RBF design, guards) read from TOML."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.estimator.settings import SETTINGS as ESTIMATOR_SETTINGS
from wmr_codegen.tomlio import check_keys, number, read_toml

LAWS = ("proposed", "linear", "world")
GUARDS = ("damped", "none")
H_AT = ("measured", "target")
N_INPUTS = 6  # x = [v, v_d, v_d'] of (17)
N_OUTPUTS = 2


@dataclass(frozen=True)
class ControllerConfig:
    """All the numbers of the controller. Field names follow the paper's symbols."""

    law: str = "proposed"
    # kinematic loop (14), (15), (36)
    Lambda: tuple[float, float] = (5.0, 5.0)
    H: float = 0.1
    Gamma_hat_0: float = 0.5
    psi: float = 0.05
    h_at: str = "measured"  # h of (12) at the measured zeta (as printed) or at zeta_d = (c, 0)
    slip_gain: float = 0.0  # 1/s^2, rate of the slip estimate chi_hat' = slip_gain e; 0 = no estimate
    slip_max: float = 0.0  # m/s, projection radius of chi_hat (the bound Gamma of Assumption 4); 0 = none
    # dynamic loop (19), (20), (37)
    K: tuple[float, float] = (3.0, 3.0)
    alpha: float = 1.0 / 3.0
    P: float = 1.0
    gamma_hat_0: float = 2.0
    kappa: float = 0.05
    sample_gain: float = 0.0  # rho: chord gains inside the layers <= rho lambda_min(M)/dt; 0 = off
    layer_gain_max: float = 0.0  # N m s/rad: and <= this at any rate (DECISIONS: gains for real sensors); 0 = no such bound
    damping: float = 0.0  # 1/s: -w_d M s added to (19), M the nominal inertia of (5) (DECISIONS: gains for real sensors); 0 = off
    damping_max: float = 0.0  # N m: norm bound of that term; 0 = none
    torque_filter: float = 0.0  # rad/s: tau_f' = w_tau (tau - tau_f), the torque sent (DECISIONS: gains for real sensors); 0 = off
    # RBF network (6)-(10), (23)
    hidden: int = 20
    input_scale: tuple[float, ...] = (10.0, 10.0, 10.0, 10.0, 20.0, 20.0)
    centre_span: float = 1.0
    width: float = 1.0
    Q: float = 2.0
    weight_law_sign: int = 1
    W0_low: float = 0.0
    W0_high: float = 1.0
    seed: int = 2024
    # guard of the zeta_1 = 0 singularity
    singularity: str = "damped"
    mu: float = 0.02
    v_max: float = 0.0
    # robust adaptation: dead zone in the boundary layers, projection onto bounds
    dead_zone: bool = False
    Gamma_hat_max: float = 0.0
    gamma_hat_max: float = 0.0
    W_max: float = 0.0
    # the estimator firmware's settings (estimator.settings): run-time inputs of the loop and of the C
    q_bias: float = ESTIMATOR_SETTINGS["q_bias"]
    q_slip: float = ESTIMATOR_SETTINGS["q_slip"]
    q_lateral: float = ESTIMATOR_SETTINGS["q_lateral"]
    q_slip_rate: float = ESTIMATOR_SETTINGS["q_slip_rate"]
    output_gain: float = ESTIMATOR_SETTINGS["output_gain"]
    wheel_bandwidth: float = ESTIMATOR_SETTINGS["wheel_bandwidth"]
    innovation_gate: float = ESTIMATOR_SETTINGS["innovation_gate"]
    reset_after: float = ESTIMATOR_SETTINGS["reset_after"]
    # Normalized keys (controller/scales.py): (key, value) pairs in the robot's own units, resolved
    # into the fields above on a robot by controller.robot.for_robot; empty = every field absolute.
    relative: tuple[tuple[str, Any], ...] = ()
    # The robot's scales (speed_scale Omega, torque_scale T) a resolved configuration was resolved with;
    # informative only (the C header states them), so not compared and not in to_dict.
    resolved_scales: tuple[tuple[str, float], ...] = dataclasses.field(default=(), compare=False)

    # Derived quantities --------------------------------------------------
    @property
    def n_adapt(self) -> int:
        """Length of adapt = [Gamma_hat, gamma_hat, vec(W_hat), (chi_hat), (tau_f)]."""
        return 2 + self.n_sigma * N_OUTPUTS + (2 if self.estimates_slip else 0) + (2 if self.filters_torque else 0)

    @property
    def filters_torque(self) -> bool:
        """Whether the torque sent is (19) through a first-order low-pass (two more states; DECISIONS: gains for real sensors)."""
        return self.torque_filter > 0

    @property
    def estimates_slip(self) -> bool:
        """Whether the kinematic loop carries the slip estimate chi_hat (two more states)."""
        return self.slip_gain > 0 and self.law != "world"

    @property
    def n_sigma(self) -> int:
        """Length of sigma = [1, sigma_1..sigma_N] of (8)."""
        return self.hidden + 1

    def centres(self) -> np.ndarray:
        """xi_i of (6) in scaled input units: evenly spaced on the diagonal, hidden x 6."""
        t = np.linspace(-self.centre_span, self.centre_span, self.hidden)
        return np.repeat(t[:, None], N_INPUTS, axis=1)

    def estimator_settings(self) -> dict[str, float]:
        """The estimator firmware's settings, estimator.settings.SETTINGS' keys."""
        return {k: getattr(self, k) for k in ESTIMATOR_SETTINGS}

    def W0(self) -> np.ndarray:
        """W_hat(0), (hidden+1) x 2, uniform in [W0_low, W0_high) from `seed`."""
        rng = np.random.default_rng(self.seed)
        return rng.uniform(self.W0_low, self.W0_high, size=(self.n_sigma, N_OUTPUTS))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        out = {k: list(v) if isinstance(v, tuple) else v for k, v in d.items() if k not in ("relative", "resolved_scales")}
        if self.relative:  # only then, so that an absolute configuration records what it always did
            out["relative"] = {k: list(v) if isinstance(v, tuple) else v for k, v in self.relative}
        return out

    @property
    def is_relative(self) -> bool:
        """Whether some numbers are in the robot's units (resolved on a robot before use)."""
        return bool(self.relative)

    def replace(self, **changes: Any) -> "ControllerConfig":
        """A copy with some fields (or normalized keys, `X_rel`) changed; unknown names are rejected.

        An absolute value replaces the normalized key that stood for it: cfg.replace(v_max=20.0)
        bounds the wheels at 20 rad/s on any robot."""
        from wmr_codegen.controller.scales import RULES, SCALE_KEYS

        names = {f.name for f in dataclasses.fields(self)}
        rel_names = set(RULES) | set(SCALE_KEYS)
        unknown = set(changes) - names - rel_names
        if unknown:
            raise TypeError(f"unknown controller option(s): {', '.join(sorted(unknown))}")
        relative = dict(self.relative)
        for key in [k for k in relative if k in RULES and RULES[k][0] in changes]:
            del relative[key]
        relative.update({k: tuple(v) if isinstance(v, list) else v for k, v in changes.items() if k in rel_names})
        absolute = {k: v for k, v in changes.items() if k in names and k not in ("relative", "resolved_scales")}
        if "relative" in changes:
            relative = dict(changes["relative"])
        return validate(dataclasses.replace(self, relative=tuple(relative.items()), **absolute), "<replace>")


_SECTIONS: dict[str, tuple[str, ...]] = {
    "kinematic": ("Lambda", "H", "Gamma_hat_0", "psi", "h_at", "slip_gain", "slip_max"),
    "dynamic": ("K", "alpha", "P", "gamma_hat_0", "kappa", "sample_gain", "layer_gain_max", "damping", "damping_max", "torque_filter"),
    "rbf": ("hidden", "input_scale", "centre_span", "width", "Q", "weight_law_sign", "W0_low", "W0_high", "seed"),
    "guard": ("singularity", "mu", "v_max"),
    "adaptation": ("dead_zone", "Gamma_hat_max", "gamma_hat_max", "W_max"),
    "estimator": tuple(ESTIMATOR_SETTINGS),
}
# The normalized keys of each section (controller/scales.py), beside the absolute ones.
_RELATIVE: dict[str, tuple[str, ...]] = {
    "dynamic": ("K_rel", "P_rel", "gamma_hat_0_rel", "kappa_rel", "layer_gain_max_rel", "damping_max_rel"),
    "rbf": ("input_scale_rel", "Q_rel", "W0_low_rel", "W0_high_rel"),
    "guard": ("mu_rel", "v_max_rel"),
    "adaptation": ("gamma_hat_max_rel", "W_max_rel"),
    "scales": ("inertia_rate",),
}


def data_path(name: str) -> Path:
    return Path(str(resources.files("wmr_codegen") / "data" / name))


def default_config_path() -> Path:
    """The default controller: smooth, chatter-free and unclipped under 30 N m (docs/DECISIONS.md, S)."""
    return data_path("controller_smooth.toml")


def paper_config_path() -> Path:
    """The paper's Section 4 values with the proof's signs and the damped zeta_1 = 0 guard."""
    return data_path("controller_paper.toml")


def as_printed_config_path() -> Path:
    return data_path("controller_as_printed.toml")


def _vector(value: Any, n: int, file: str, key: str, positive: bool) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise InputError(file, key, f"must be a list of {n} numbers (got {value!r})")
    return tuple(number(x, file, key, positive=positive) for x in value)


def _integer(value: Any, file: str, key: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(file, key, f"not an integer (got {value!r})")
    if value < minimum:
        raise InputError(file, key, f"must be at least {minimum} (got {value!r})")
    return value


def load_config(path: str | Path | None = None) -> ControllerConfig:
    """Read a controller TOML; None is the packaged default. Missing keys keep the defaults."""
    p = default_config_path() if path is None else Path(path)
    f = str(p)
    table = read_toml(p)
    check_keys(table, ("law", *_SECTIONS, "scales"), f)
    values: dict[str, Any] = {}
    relative: dict[str, Any] = {}
    if "law" in table:
        values["law"] = table["law"]
    for section in (*_SECTIONS, "scales"):
        keys, rel_keys = _SECTIONS.get(section, ()), _RELATIVE.get(section, ())
        sub = table.get(section, {})
        if not isinstance(sub, dict):
            raise InputError(f, section, "must be a table")
        check_keys(sub, keys + rel_keys, f, prefix=f"{section}.")
        for key in keys:
            if key in sub:
                values[key] = (section, sub[key])
        for key in rel_keys:
            if key in sub:
                if key.endswith("_rel") and key.removesuffix("_rel") in sub:
                    raise InputError(f, f"{section}.{key}", f"give {key.removesuffix('_rel')} (absolute) or {key} "
                                     "(in the robot's units), not both")
                relative[key] = _relative_value(sub[key], f, f"{section}.{key}", key)
    cfg_kwargs: dict[str, Any] = {}
    for name, entry in values.items():
        if name == "law":
            cfg_kwargs[name] = entry
            continue
        section, raw = entry
        key = f"{section}.{name}"
        if name in ("Lambda", "K"):
            cfg_kwargs[name] = _vector(raw, 2, f, key, positive=True)
        elif name == "input_scale":
            cfg_kwargs[name] = _vector(raw, N_INPUTS, f, key, positive=True)
        elif name in ("hidden", "seed"):
            cfg_kwargs[name] = _integer(raw, f, key, minimum=1 if name == "hidden" else 0)
        elif name == "weight_law_sign":
            if raw not in (1, -1) or isinstance(raw, bool):
                raise InputError(f, key, f"must be 1 or -1 (got {raw!r})")
            cfg_kwargs[name] = int(raw)
        elif name in ("singularity", "h_at"):
            if not isinstance(raw, str):
                raise InputError(f, key, f"not a string (got {raw!r})")
            cfg_kwargs[name] = raw
        elif name == "dead_zone":
            if not isinstance(raw, bool):
                raise InputError(f, key, f"must be true or false (got {raw!r})")
            cfg_kwargs[name] = raw
        else:
            cfg_kwargs[name] = number(raw, f, key)
    return validate(ControllerConfig(**cfg_kwargs, relative=tuple(relative.items())), f)


def _relative_value(raw: Any, file: str, key: str, name: str) -> Any:
    """A normalized key's value: non-negative and at most MAX_GAIN (vectors: positive entries)."""
    from wmr_codegen.controller.scales import VECTORS

    if name in VECTORS:
        return _vector(raw, VECTORS[name], file, key, positive=True)
    return number(raw, file, key, nonnegative=not name.startswith("W0_"), bound=MAX_GAIN)


def validate(cfg: ControllerConfig, file: str) -> ControllerConfig:
    """Range checks that need more than one number's type."""
    if cfg.law not in LAWS:
        raise InputError(file, "law", f"must be one of {', '.join(LAWS)} (got {cfg.law!r})")
    if cfg.singularity not in GUARDS:
        raise InputError(file, "guard.singularity", f"must be one of {', '.join(GUARDS)} (got {cfg.singularity!r})")
    if cfg.h_at not in H_AT:
        raise InputError(file, "kinematic.h_at", f"must be one of {', '.join(H_AT)} (got {cfg.h_at!r})")
    if not 0 <= cfg.sample_gain < 1:
        raise InputError(file, "dynamic.sample_gain", f"must satisfy 0 <= sample_gain < 1 (got {cfg.sample_gain!r})")
    if not 0 < cfg.alpha < 1:
        raise InputError(file, "dynamic.alpha", f"must satisfy 0 < alpha < 1 (got {cfg.alpha!r})")
    for key, val, strict in (
        ("kinematic.H", cfg.H, False), ("kinematic.Gamma_hat_0", cfg.Gamma_hat_0, False),
        ("kinematic.psi", cfg.psi, False), ("dynamic.P", cfg.P, False),
        ("dynamic.gamma_hat_0", cfg.gamma_hat_0, False), ("dynamic.kappa", cfg.kappa, False),
        ("rbf.width", cfg.width, True), ("rbf.Q", cfg.Q, False), ("rbf.centre_span", cfg.centre_span, False),
        ("guard.mu", cfg.mu, cfg.singularity == "damped"), ("guard.v_max", cfg.v_max, False),
        ("adaptation.Gamma_hat_max", cfg.Gamma_hat_max, False), ("adaptation.gamma_hat_max", cfg.gamma_hat_max, False),
        ("adaptation.W_max", cfg.W_max, False),
        ("kinematic.slip_gain", cfg.slip_gain, False), ("kinematic.slip_max", cfg.slip_max, False),
        ("dynamic.torque_filter", cfg.torque_filter, False),
        ("dynamic.damping", cfg.damping, False), ("dynamic.damping_max", cfg.damping_max, False),
        ("dynamic.layer_gain_max", cfg.layer_gain_max, False),
        ("estimator.q_bias", cfg.q_bias, False), ("estimator.q_slip", cfg.q_slip, False),
        ("estimator.q_lateral", cfg.q_lateral, False), ("estimator.q_slip_rate", cfg.q_slip_rate, False),
        ("estimator.wheel_bandwidth", cfg.wheel_bandwidth, True),
        ("estimator.innovation_gate", cfg.innovation_gate, False), ("estimator.reset_after", cfg.reset_after, False),
    ):
        if val < 0 or (strict and val == 0):
            raise InputError(file, key, f"must be {'positive' if strict else 'non-negative'} (got {val!r})")
    _check_sizes_and_magnitudes(cfg, file)
    if not cfg.W0_low <= cfg.W0_high:
        raise InputError(file, "rbf.W0_high", "must not be below rbf.W0_low")
    for key, cap, start in (
        ("adaptation.Gamma_hat_max", cfg.Gamma_hat_max, cfg.Gamma_hat_0),
        ("adaptation.gamma_hat_max", cfg.gamma_hat_max, cfg.gamma_hat_0),
    ):
        if 0 < cap < start:
            raise InputError(file, key, f"must not be below the initial value {start!r} (got {cap!r})")
    if 0 < cfg.W_max < float(np.linalg.norm(cfg.W0())):
        raise InputError(file, "adaptation.W_max", f"must not be below |W_hat(0)|_F = {np.linalg.norm(cfg.W0()):.4g} (got {cfg.W_max!r})")
    for key, vec in (("kinematic.Lambda", cfg.Lambda), ("dynamic.K", cfg.K)):
        if len(vec) != 2 or min(vec) <= 0:
            raise InputError(file, key, "must be two positive numbers")
    _check_relative(cfg, file)
    return cfg


def _check_relative(cfg: ControllerConfig, file: str) -> None:
    """The normalized keys: known, finite, in range (as load_config reads them), W0_low_rel <= W0_high_rel."""
    from wmr_codegen.controller.scales import RULES, SCALE_KEYS, VECTORS

    rel = dict(cfg.relative)
    for name, value in rel.items():
        if name not in RULES and name not in SCALE_KEYS:
            raise InputError(file, name, "unknown normalized key")
        if name in VECTORS:
            if not isinstance(value, (tuple, list)) or len(value) != VECTORS[name]:
                raise InputError(file, name, f"must be a list of {VECTORS[name]} numbers (got {value!r})")
            values = list(value)
        else:
            values = [value]
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not abs(v) <= MAX_GAIN or (
                    v < 0 and not name.startswith("W0_")) or (name in VECTORS and not v > 0):
                raise InputError(file, name, f"must be {'positive' if name in VECTORS else 'non-negative'} and at most "
                                 f"{MAX_GAIN:g} (got {value!r})")
    if rel.get("W0_low_rel", 0.0) > rel.get("W0_high_rel", float("inf")):
        raise InputError(file, "rbf.W0_high_rel", "must not be below rbf.W0_low_rel")
    # The checks of validate() between a bound and its start, where both are in units of T.
    g0, gmax = rel.get("gamma_hat_0_rel"), rel.get("gamma_hat_max_rel", 0.0)
    if g0 is not None and 0 < gmax < g0:
        raise InputError(file, "adaptation.gamma_hat_max_rel", f"must not be below the initial value {g0!r} (got {gmax!r})")
    if "W0_low_rel" in rel and "W0_high_rel" in rel and 0 < rel.get("W_max_rel", 0.0):
        w0 = dataclasses.replace(cfg, W0_low=rel["W0_low_rel"], W0_high=rel["W0_high_rel"], relative=()).W0()
        if rel["W_max_rel"] < float(np.linalg.norm(w0)):
            raise InputError(file, "adaptation.W_max_rel", f"must not be below |W_hat(0)|_F = {np.linalg.norm(w0):.4g} "
                             f"in units of T (got {rel['W_max_rel']!r})")


# Input limits (docs/DECISIONS.md, "Input limits") ------------------------------
# The C step is O(hidden) operations and its state 2 (hidden + 1) reals; at 1000
# the kernel is about 1 MB of C and a 40 s run at 1 kHz holds about 2 GB.
# Larger networks ran out of memory (hidden = 10^5: bad_alloc; 10^9: 24 GB).
MAX_HIDDEN = 1000
# numpy's default_rng takes any non-negative integer; 64 bits is what a seed needs.
MAX_SEED = 2**64 - 1
# Gains, layers and weights are O(1)-O(100) in the paper. 1e6 keeps every
# product of the laws, and every constant written into the C, finite in float32
# (largest 3.4e38) with a wide margin.
MAX_GAIN = 1e6
# width and input_scale divide: 1/(2 width^2) and x/scale stay below 1e12.
# Outside [1e-6, 1e6] a scaled Gaussian is a constant or a spike at float resolution.
MIN_SCALE, MAX_SCALE = 1e-6, 1e6
# mu of the damped guard enters as mu^2 and mu^4: 1e-6 keeps mu^4 = 1e-24 a
# normal float32, and above 1e3 the guard would swamp h (whose entries are ~ r).
MIN_MU, MAX_MU = 1e-6, 1e3


def _check_sizes_and_magnitudes(cfg: ControllerConfig, file: str) -> None:
    """Bounds that keep the controller buildable and finite in double and float32.

    Every comparison is on a finite float or an int, so none can overflow.
    """
    if isinstance(cfg.hidden, bool) or not isinstance(cfg.hidden, int) or not 1 <= cfg.hidden <= MAX_HIDDEN:
        raise InputError(file, "rbf.hidden", f"must be an integer from 1 to {MAX_HIDDEN} (got {cfg.hidden!r})")
    if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or not 0 <= cfg.seed <= MAX_SEED:
        raise InputError(file, "rbf.seed", f"must be an integer from 0 to 2**64 - 1 (got {cfg.seed!r})")
    for key, val in (
        ("kinematic.H", cfg.H), ("kinematic.Gamma_hat_0", cfg.Gamma_hat_0), ("kinematic.psi", cfg.psi),
        ("dynamic.P", cfg.P), ("dynamic.gamma_hat_0", cfg.gamma_hat_0), ("dynamic.kappa", cfg.kappa),
        ("rbf.Q", cfg.Q), ("rbf.centre_span", cfg.centre_span), ("guard.v_max", cfg.v_max),
        ("rbf.W0_low", cfg.W0_low), ("rbf.W0_high", cfg.W0_high),
        ("dynamic.torque_filter", cfg.torque_filter), ("dynamic.damping", cfg.damping), ("dynamic.damping_max", cfg.damping_max),
        ("dynamic.layer_gain_max", cfg.layer_gain_max),
        *((("kinematic.Lambda", x) for x in cfg.Lambda)), *((("dynamic.K", x) for x in cfg.K)),
        ("estimator.q_bias", cfg.q_bias), ("estimator.q_slip", cfg.q_slip), ("estimator.q_lateral", cfg.q_lateral),
        ("estimator.q_slip_rate", cfg.q_slip_rate),
        ("estimator.wheel_bandwidth", cfg.wheel_bandwidth), ("estimator.innovation_gate", cfg.innovation_gate),
        ("estimator.reset_after", cfg.reset_after),
    ):
        if not abs(val) <= MAX_GAIN:
            raise InputError(file, key, f"must be at most {MAX_GAIN:g} in magnitude (got {val!r})")
    for key, val in (("rbf.width", cfg.width), *((("rbf.input_scale", x) for x in cfg.input_scale))):
        if not MIN_SCALE <= val <= MAX_SCALE:
            raise InputError(file, key, f"must be from {MIN_SCALE:g} to {MAX_SCALE:g} (got {val!r})")
    if not float(cfg.reset_after).is_integer():
        raise InputError(file, "estimator.reset_after", f"must be a whole number of fixes, 0 for never (got {cfg.reset_after!r})")
    if not 0 < cfg.output_gain <= 1:
        raise InputError(file, "estimator.output_gain", f"must satisfy 0 < output_gain <= 1 (got {cfg.output_gain!r})")
    if cfg.singularity == "damped" and not MIN_MU <= cfg.mu <= MAX_MU:
        raise InputError(file, "guard.mu", f"must be from {MIN_MU:g} to {MAX_MU:g} with the damped guard (got {cfg.mu!r})")
    if not abs(cfg.mu) <= MAX_MU:
        raise InputError(file, "guard.mu", f"must be at most {MAX_MU:g} (got {cfg.mu!r})")
