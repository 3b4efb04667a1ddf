"""`wmr-codegen tune`: a seeded, resumable search whose certificate is a plain sweep (small problems)."""
from __future__ import annotations

import csv
import dataclasses

import pytest

pytest.importorskip("optuna")

from wmr_codegen.controller.config import load_config  # noqa: E402
from wmr_codegen.errors import InputError  # noqa: E402
from wmr_codegen.tune import Request, tune  # noqa: E402
from wmr_codegen.tune import problem as tune_problem  # noqa: E402

# Exact states, Example 1 cut to 2 s: a trial is a few milliseconds of loop.
SMALL = Request(robot=None, scenarios=("example1",), sensors="ideal", estimator="ekf", rate=1000.0, tau_max=None, bounds="ideal",
                start=None, mass=(0.7, 1.3), inertia=(0.7, 1.3), slip=(0.0, 1.0), points=2, seed=3, trials=6, timeout_min=None,
                sampler="cmaes", certificate_runs=500, certificate_seed=None, knobs=("Lambda", "damping", "torque_filter", "Q"),
                duration=2.0)


def _params(out) -> list[tuple]:
    with open(out / "trials.csv") as f:
        rows = list(csv.DictReader(f))
    return [tuple(float(r[k]) for k in ("Lambda", "damping", "torque_filter", "Q")) for r in rows]


@pytest.mark.parametrize("sampler", ["cmaes", "tpe"])
def test_the_same_seed_gives_the_same_trial_sequence_and_another_seed_another(tmp_path, sampler):
    req = dataclasses.replace(SMALL, sampler=sampler)
    a = tune(req, tmp_path / "a", progress=False, say=lambda *_: None, certify=False)
    b = tune(req, tmp_path / "b", progress=False, say=lambda *_: None, certify=False)
    c = tune(dataclasses.replace(req, seed=4), tmp_path / "c", progress=False, say=lambda *_: None, certify=False)
    pa, pb, pc = _params(tmp_path / "a"), _params(tmp_path / "b"), _params(tmp_path / "c")
    assert len(pa) == 6 and pa == pb
    assert pa[0] == pc[0]  # the start configuration is the first trial of both
    assert pa[1:] != pc[1:]
    assert a["best"]["objective"] == b["best"]["objective"]
    body = [(tmp_path / d / "tuned.toml").read_text().split("\nlaw =")[1] for d in "ab"]  # the header has the wall time
    assert body[0] == body[1]
    assert c["trials"] == 6


def test_the_certificate_equals_a_plain_sweep_of_its_spec_row_for_row(tmp_path):
    import pandas as pd

    from wmr_codegen.sim.sweep import sweep

    out = tmp_path / "t"
    facts = tune(dataclasses.replace(SMALL, trials=2, duration=1.0), out, progress=False, say=lambda *_: None)
    cert = pd.read_parquet(out / "certificate" / "results.parquet")
    plain = sweep(out / "certificate.toml", tmp_path / "plain", progress=False)
    assert len(cert) >= 500
    pd.testing.assert_frame_equal(cert.reset_index(drop=True), plain.reset_index(drop=True), check_like=False)
    # its seed is not the search's, and its figures are those of the report
    text = (out / "certificate.toml").read_text()
    assert f"seed = {SMALL.seed + 1}" in text and (out / "search" / "spec.toml").read_text().count(f"seed = {SMALL.seed}\n") == 1
    c = facts["certificate"]["tuned"]
    feas = plain["feasible"].astype(bool)
    assert c["runs"] == len(plain) and c["feasible"] == int(feas.sum())
    assert c["success_feasible"] == pytest.approx(plain.loc[feas, "success"].mean())


def test_the_tuned_file_loads_like_any_configuration_and_says_what_it_was_tuned_for(tmp_path):
    out = tmp_path / "t"
    facts = tune(SMALL, out, progress=False, say=lambda *_: None, certify=False)
    tuned = out / "tuned.toml"
    best = facts["best"]["number"]
    assert load_config(tuned) == load_config(out / "trials" / f"trial-{best:04d}.toml")
    head = tuned.read_text().split("law =")[0]
    for what in ("robot:", "sensors: ideal", "scenarios: example1", "bounds: ideal", "seed 3", "budget 6 trials"):
        assert what in head
    report = (out / "report.md").read_text()
    for what in ("## Convergence", "## Margins per bound", "## The knobs", "## Certificate"):
        assert what in report
    assert (out / "convergence.png").stat().st_size > 0


class Cut(Exception):
    """Stands for an interrupt inside a trial (pytest keeps KeyboardInterrupt for itself)."""


def test_resume_after_an_interrupt_runs_no_finished_trial_again(tmp_path, monkeypatch):
    out = tmp_path / "t"
    seen: list[str] = []
    armed = [True]
    real = tune_problem.Evaluator.evaluate

    def counting(self, name, config, knobs=True):
        seen.append(name)
        if armed[0] and len(seen) == 4:  # the start, then trials 0, 1 and 2 cut short
            armed[0] = False
            raise Cut
        return real(self, name, config, knobs)

    monkeypatch.setattr(tune_problem.Evaluator, "evaluate", counting)
    with pytest.raises(Cut):
        tune(SMALL, out, progress=False, say=lambda *_: None, certify=False)
    assert seen == ["start", "trial 0", "trial 1", "trial 2"]
    with pytest.raises(InputError, match="--resume"):
        tune(SMALL, out, progress=False, say=lambda *_: None, certify=False)
    with pytest.raises(InputError, match="other inputs"):
        tune(dataclasses.replace(SMALL, seed=9), out, resume=True, progress=False, say=lambda *_: None, certify=False)
    seen.clear()
    tune(SMALL, out, resume=True, progress=False, say=lambda *_: None, certify=False)
    # trial 2 was cut short: it is asked anew (as trial 3); trials 0 and 1 and the start are not run again
    assert seen == ["trial 3", "trial 4", "trial 5", "trial 6"]
    assert len(_params(out)) == SMALL.trials


def test_bad_bounds_and_budgets_are_one_line_errors(tmp_path, capsys):
    from wmr_codegen.cli import main

    for argv, key in ((["--bounds", "nope"], "--bounds"), (["--certificate-runs", "100"], "--certificate-runs"),
                      (["--slip", "2:1"], "--slip"), (["--knobs", "alpha"], "--knobs")):
        assert main(["tune", "--out", str(tmp_path / "x"), "--no-progress", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and key in err[0]


def test_margins_and_the_clipped_share_bound_judge_each_run():
    """1 - v/b inside a bound, -ln(v/b) beyond it, -10 for a run that stopped; the share of a run clipped
    (the transient too) is a bound of its own in the sweep's success and in the margins."""
    import numpy as np
    import pandas as pd

    from wmr_codegen.sim.sweep.judge import success
    from wmr_codegen.sim.sweep.spec import Spec
    from wmr_codegen.tune import bounds as bnd

    df = pd.DataFrame({"status": ["ok", "above_bound", "stopped"], "finished": [True, True, False], "steady_state_max_abs_e_1": [0.0125, 0.05, 0.01],
                       "steady_state_max_abs_e_2": [0.0065, 0.0065, 0.01], "steady_state_peak_abs_tau_R": [1.0, 1.0, 1.0],
                       "steady_state_peak_abs_tau_L": [2.5, 1.0, 1.0], "tau_variation_R": [0.01, 0.01, 0.01],
                       "tau_variation_L": [0.01, 0.01, 0.01], "steady_state_saturated_fraction": [0.0, 0.0, 0.0],
                       "clipped_fraction": [0.0, 0.05, 0.0]})
    b = {**bnd.ROWS["lab"], "max_clipped_fraction": 0.01}
    m = bnd.margins(df, b)
    assert m["max_abs_e"][0] == pytest.approx(0.5) and m["max_abs_tau"][0] == pytest.approx(0.5)
    assert m["max_abs_e"][1] == pytest.approx(-np.log(2.0))
    assert m["max_clipped_fraction"][1] == pytest.approx(-np.log(5.0)) and m["max_clipped_fraction"][0] == 1.0
    assert all(v[2] == bnd.FLOOR for v in m.values())
    spec = Spec("t", "t", "example1", 3, 0, (), {}, {k: v for k, v in b.items()})
    assert list(success(df, spec)) == [True, False, False]
    df.loc[1, "steady_state_max_abs_e_1"] = 0.01
    assert list(success(df, spec)) == [True, False, False]  # clipped in 5 % of its samples
    assert list(success(df, Spec("t", "t", "example1", 3, 0, (), {}, dict(bnd.ROWS["lab"])))) == [True, True, False]
