"""The bounds `tune` meets, and each run's normalised margin to each of them.

The rows are those of the packaged sweep specs and docs/DECISIONS.md (the sensors' rows):

  ideal  steady-state max|e| <= 0.05 m, peak |tau| <= 2 N m, tau variation <= 0.05 N m a sample
         (the `postures` spec's)
  lab    max|e| <= [0.025, 0.013] m, peak <= 5 N m, variation <= 0.05 (the `robustness` spec's)
  field  max|e| <= 0.05 m, peak <= 10 N m, variation <= 0.1

and every row asks for no steady-state sample at the actuator limit. `tune` adds, unless told
otherwise, that at most 1 % of a run's samples are clipped, the transient included
(max_clipped_fraction): without it a search on the 128 kg AGV found gains that meet the lab row in
the steady state and sit at the limit for 11 % of Example 2. A bounds TOML has the keys of a sweep
spec's [success] table. The margin of a figure v to its bound b is 1 - v/b within the bound
(1 a perfect run, 0 the bound) and -ln(v/b) beyond it (the same value and slope at the bound, and a
miss by a factor of 20 is -3, not -19, so that one bad run does not flatten every other difference);
a run that diverged gets FLOOR on every bound, and a sample at the limit (against a bound of none)
-1 less its share.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from wmr_codegen.sim.sweep.judge import finished
from wmr_codegen.errors import InputError
from wmr_codegen.sim.scenario import MAX_MAGNITUDE

ROWS: dict[str, dict[str, float]] = {
    "ideal": {"max_abs_e": 0.05, "max_abs_tau": 2.0, "max_saturated_fraction": 0.0, "max_tau_variation": 0.05},
    "lab": {"max_abs_e": 0.025, "max_abs_e_2": 0.013, "max_abs_tau": 5.0, "max_saturated_fraction": 0.0, "max_tau_variation": 0.05},
    "field": {"max_abs_e": 0.05, "max_abs_tau": 10.0, "max_saturated_fraction": 0.0, "max_tau_variation": 0.1},
}
FLOOR = -10.0  # the margin of a run that diverged; every margin is clipped to [FLOOR, 1]
# The figures a margin is taken on: (bound key, label, unit).
BOUNDS = (("max_abs_e", "steady-state max|e_1|", "m"), ("max_abs_e_2", "steady-state max|e_2|", "m"),
          ("max_abs_tau", "steady-state peak |tau|", "N m"), ("max_tau_variation", "tau variation", "N m/sample"),
          ("max_saturated_fraction", "steady-state share at the limit", ""),
          ("max_clipped_fraction", "share of the run clipped", ""))


def load_bounds(text: str) -> tuple[str, dict[str, float]]:
    """(name, bounds) of a row name or a bounds TOML (the keys of a sweep spec's [success])."""
    if text in ROWS:
        return text, dict(ROWS[text])
    path = Path(text)
    if not path.suffix == ".toml" and not path.exists():
        raise InputError("command line", "--bounds", f"must be {', '.join(ROWS)} or a bounds TOML (got {text!r})")
    from wmr_codegen.tomlio import check_keys, number, read_toml

    t = read_toml(path)
    f = str(path)
    keys = ("max_abs_e", "max_abs_tau", "max_saturated_fraction", "max_tau_variation", "max_clipped_fraction")
    check_keys(t, keys, f)
    # The values given are checked before the keys missing, so that a bad value is named as such; the
    # bound is the sweep spec's (its [success] carries them), so a value it would refuse is refused here.
    out: dict[str, float] = {}
    e = t.get("max_abs_e")
    if isinstance(e, list):
        if len(e) != 2:
            raise InputError(f, "max_abs_e", f"is a bound or [e_1, e_2] (got {e!r})")
        out["max_abs_e"], out["max_abs_e_2"] = (number(v, f, "max_abs_e", positive=True, bound=MAX_MAGNITUDE) for v in e)
    elif e is not None:
        out["max_abs_e"] = number(e, f, "max_abs_e", positive=True, bound=MAX_MAGNITUDE)
    for k in keys[1:]:
        if k in t:
            out[k] = number(t[k], f, k, nonnegative=True, positive=k not in ("max_saturated_fraction", "max_clipped_fraction"),
                            bound=MAX_MAGNITUDE)
    check_keys(t, keys, f, required=("max_abs_e", "max_abs_tau"))
    return path.stem, out


def e2_bound(bounds: dict) -> float:
    return bounds.get("max_abs_e_2", bounds["max_abs_e"])


def figures(df) -> dict[str, np.ndarray]:
    """The figure each bound judges, one value per row of a sweep's results (NaN where it has none)."""
    return {
        "max_abs_e": df["steady_state_max_abs_e_1"].to_numpy(float),
        "max_abs_e_2": df["steady_state_max_abs_e_2"].to_numpy(float),
        "max_abs_tau": np.maximum(df["steady_state_peak_abs_tau_R"], df["steady_state_peak_abs_tau_L"]).to_numpy(float),
        "max_tau_variation": np.maximum(df["tau_variation_R"], df["tau_variation_L"]).to_numpy(float),
        "max_saturated_fraction": df["steady_state_saturated_fraction"].astype(float).fillna(0.0).to_numpy(float),
        "max_clipped_fraction": df["clipped_fraction"].astype(float).fillna(0.0).to_numpy(float),
    }


def margins(df, bounds: dict) -> dict[str, np.ndarray]:
    """{bound key: margin per row}, for the bounds given (max_abs_e_2 always, e_2's own or e_1's)."""
    fig = figures(df)
    ok = finished(df).to_numpy() & np.isfinite(fig["max_abs_e"])  # ran to its end; the bounds judge the rest
    out = {}
    for key, _, _ in BOUNDS:
        if key not in bounds and key != "max_abs_e_2":
            continue
        b = e2_bound(bounds) if key == "max_abs_e_2" else bounds[key]
        v = fig[key]
        if key in ("max_saturated_fraction", "max_clipped_fraction") and b == 0:
            m = np.where(v > 0, FLOOR / 10 - v, 1.0)
        else:
            ratio = v / b
            with np.errstate(divide="ignore", invalid="ignore"):
                m = np.where(ratio <= 1.0, 1.0 - ratio, -np.log(np.maximum(ratio, 1.0)))
        m = np.where(ok & np.isfinite(m), m, FLOOR)
        out[key] = np.clip(m, FLOOR, 1.0)
    return out


def demand(df) -> np.ndarray:
    """The steady-state torque perfect tracking needs (N m): sim.feasibility's share of the torque
    available times the run's limit (the torque available, on a plant without a torque-speed line)."""
    return (df["feasible_torque_share"].astype(float) * df["tau_max_applied"].astype(float)).to_numpy()


def attainable(df, bounds: dict) -> np.ndarray:
    """The runs the bounds can be met on: feasible (sim.feasibility: within the robot's wheel-speed
    bound and torque limit) and needing no more steady-state torque for perfect tracking than the peak
    bound allows. On the others no controller meets the bounds (Example 1 above slip x1.0 turns
    for ever and needs about 9 N m in the steady state, above the lab row's 5)."""
    feasible = df["feasible"].astype(bool).to_numpy() if "feasible" in df else np.ones(len(df), bool)
    if "feasible_torque_share" not in df:
        return feasible
    return feasible & ~(demand(df) > bounds["max_abs_tau"])


def bound_of(bounds: dict, key: str) -> float:
    return e2_bound(bounds) if key == "max_abs_e_2" else bounds[key]


def describe(bounds: dict) -> str:
    e = f"[{bounds['max_abs_e']:g}, {e2_bound(bounds):g}] m" if "max_abs_e_2" in bounds else f"{bounds['max_abs_e']:g} m"
    parts = [f"steady-state max|e| <= {e}", f"peak |tau| <= {bounds['max_abs_tau']:g} N m"]
    if "max_tau_variation" in bounds:
        parts.append(f"tau variation <= {bounds['max_tau_variation']:g} N m a sample")
    if "max_saturated_fraction" in bounds:
        sat = bounds["max_saturated_fraction"]
        parts.append("never at the limit in the steady state" if sat == 0 else f"steady-state share at the limit <= {sat:g}")
    if "max_clipped_fraction" in bounds:
        parts.append(f"at most {100 * bounds['max_clipped_fraction']:g} % of a run's samples clipped, the transient too")
    return ", ".join(parts)
