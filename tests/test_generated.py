"""generated/ is reproducible, fresh, and loads into numeric functions that equal the derivation."""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from derive import symbols as S
from derive.model import TAU_DIST, X
from wmr_codegen import Model
from wmr_codegen.cli import main
from wmr_codegen.generate import render_all, stale_report
from wmr_codegen.controller.config import load_config
from wmr_codegen.params import default_params_path, load_params


def test_checked_in_generated_is_fresh(repo, capsys):
    """SymForce-style: regenerate in memory and diff against the checked-in copy."""
    code = main(["generate", "--check", "--out", str(repo / "generated")])
    out = capsys.readouterr()
    assert code == 0, f"generated/ is stale:\n{out.out}\n{out.err}"


def test_regeneration_is_byte_identical(tmp_path):
    main(["generate", "--out", str(tmp_path / "a"), "--quiet"])
    main(["generate", "--out", str(tmp_path / "b"), "--quiet"])
    a = {p.name: p.read_bytes() for p in (tmp_path / "a").rglob("*") if p.is_file()}
    b = {p.name: p.read_bytes() for p in (tmp_path / "b").rglob("*") if p.is_file()}
    assert a == b and len(a) >= 4


def test_check_reports_a_diff_and_the_update_command(tmp_path, capsys):
    out = tmp_path / "gen"
    main(["generate", "--out", str(out), "--quiet"])
    target = out / "model_report.md"
    target.write_text(target.read_text().replace("Model report", "Edited report"))
    assert main(["generate", "--check", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert "-# Edited report" in captured.out and "+# Model report" in captured.out
    assert f"wmr-codegen generate --out {out}" in captured.err


def test_changed_mass_regenerates_and_M_changes_as_the_closed_form_predicts(tmp_path):
    params_file = tmp_path / "heavier.toml"
    params_file.write_text(default_params_path().read_text().replace("m_c = 30.0", "m_c = 42.5"))
    out = tmp_path / "heavier"
    assert main(["generate", "--params", str(params_file), "--out", str(out), "--quiet"]) == 0
    base, heavy = Model.load(), Model.load(out)
    p = load_params()
    dm = 42.5 - 30.0
    # m11 and m12 are affine in m_c with slopes r^2 (b^2 + a^2)/(4b^2) and r^2 (b^2 - a^2)/(4b^2).
    r, a, b = p["r"], p["a"], p["b"]
    expected = np.array([[b**2 + a**2, b**2 - a**2], [b**2 - a**2, b**2 + a**2]]) * r**2 / (4 * b**2) * dm
    np.testing.assert_allclose(heavy.M() - base.M(), expected, rtol=1e-13, atol=1e-15)
    assert heavy.params["m_c"] == 42.5


@pytest.mark.slow  # two full derivations; test_regeneration_is_byte_identical keeps the property by default
def test_render_is_pure_and_check_of_fresh_dir_is_empty(tmp_path):
    from wmr_codegen.params import default_params_path, load_ratings

    params, ratings = load_params(), load_ratings(default_params_path())  # what `generate` renders from the table
    one, two = (render_all(params, load_config(), unmodeled={}, ratings=ratings) for _ in range(2))
    assert one.files == two.files
    main(["generate", "--out", str(tmp_path / "g"), "--quiet"])
    assert stale_report(one, tmp_path / "g") == []


@pytest.fixture(scope="module")
def lambdified(derived):
    """The derivation evaluated by SymPy itself, for comparison with the emitted CasADi."""
    p = load_params()
    num = {sym: p[sym.name] for sym in S.PARAMETERS}
    args = [*X, *S.tau, *S.slip, *S.slip_rate, *TAU_DIST]
    return {
        "xdot": sp.lambdify(args, derived.xdot.subs(num), "numpy"),
        "tau_slip": sp.lambdify([*S.v, *S.slip, *S.slip_rate], derived.reduced.tau_slip.subs(num), "numpy"),
    }


def test_emitted_functions_equal_the_symbolic_model_on_random_inputs(lambdified):
    model = Model.load()
    rng = np.random.default_rng(7)
    for _ in range(200):
        x = rng.uniform(-5, 5, 5)
        tau, dist = rng.uniform(-30, 30, 2), rng.uniform(-3, 3, 2)
        slip, rate = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)
        want = np.array(lambdified["xdot"](*x, *tau, *slip, *rate, *dist), dtype=float).ravel()
        np.testing.assert_allclose(model.xdot(x, tau, slip, rate, dist), want, rtol=1e-12, atol=1e-12)
        want_ts = np.array(lambdified["tau_slip"](*x[3:], *slip, *rate), dtype=float).ravel()
        np.testing.assert_allclose(model.tau_slip(x[3:], slip, rate), want_ts, rtol=1e-12, atol=1e-12)


def test_model_api_accepts_lists_and_arrays_and_checks_shapes():
    model = Model.load()
    assert model.M().shape == (2, 2)
    np.testing.assert_array_equal(model.B([1.0, 2.0]), model.B(np.array([1.0, 2.0])))
    assert model.xdot([0, 0, 0, 1, 1], [0, 0], [0, 0, 0], [0, 0, 0]).shape == (5,)
    with pytest.raises(ValueError, match="v must have 2 entries"):
        model.B([1.0, 2.0, 3.0])


def test_equation_5_holds_numerically():
    model = Model.load()
    rng = np.random.default_rng(3)
    x, tau = rng.normal(size=5), rng.normal(size=2)
    slip, rate = rng.normal(size=3), rng.normal(size=3)
    vdot = model.xdot(x, tau, slip, rate)[3:]
    v = x[3:]
    lhs = model.M() @ vdot + model.B(v) @ v + model.tau_slip(v, slip, rate)
    np.testing.assert_allclose(lhs, tau, rtol=1e-12, atol=1e-12)
