"""Issue 10, numbers a model or a controller may not take: overflow in the parameters and the config.
Each ends in one line and exit 2, and nothing already written is lost."""
from __future__ import annotations

import re
import shutil

import numpy as np
import pytest

from _badinput import cli, one_error_line, params_file, textbook_M, textbook_M_float, tree
from wmr_codegen.controller.config import load_config
from wmr_codegen.errors import InputError
from wmr_codegen.params import PARAMETER_KEYS, load_params


# 5. Overflow in the parameters ----------------------------------------------------------

@pytest.mark.parametrize(
    "key, value", [("b", "1e-200"), ("r", "1e200"), ("I_c", "1e30"), ("m_w", "1e-300"), ("a", "-1e13"), ("c", "1" + "0" * 400)]
)
def test_5_parameter_magnitudes_outside_the_box_name_the_key(tmp_path, key, value):
    f = params_file(tmp_path, **{key: value})
    code, _, err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    line = one_error_line(err)
    assert code == 2 and str(f) in line and f"key '{key}'" in line, line
    assert not (tmp_path / "gen").exists()


def test_5_check_inertia_blames_I_c_when_M_loses_an_eigenvalue_in_double():
    from wmr_codegen.params import check_inertia

    p = load_params()
    p["I_c"] = 1e30  # the case: accepted before, and M had an eigenvalue of exactly 0
    eig = np.linalg.eigvalsh(textbook_M(p))
    assert eig[0] <= 0  # what double makes of it
    with pytest.raises(InputError, match="not positive definite") as exc:
        check_inertia(p, "p.toml", textbook_M_float)
    assert exc.value.key == "I_c"


@pytest.mark.parametrize("key, value", [("b", 1e-200), ("r", 1e200), ("r", 1e160)])
def test_5_check_inertia_turns_overflow_into_an_input_error(key, value):
    from wmr_codegen.params import check_inertia

    p = {**load_params(), key: value}
    with pytest.raises(InputError) as exc:
        check_inertia(p, "p.toml", textbook_M_float)
    assert exc.value.key == key


def test_5_check_inertia_accepts_table_1_and_a_robot_of_other_size():
    from wmr_codegen.params import check_inertia

    check_inertia(load_params(), "t", textbook_M_float)
    check_inertia({**load_params(), "m_c": 3.0, "I_c": 0.1, "b": 0.05, "r": 0.02}, "t", textbook_M_float)


def test_5_generate_refuses_an_ill_conditioned_M_after_the_derivation(tmp_path, repo):
    """In range key by key, but cond(M) ~ 1e22: the derivation runs, then the check refuses."""
    f = params_file(tmp_path, I_c="1e12", b="1e-6")
    out = tmp_path / "gen"
    shutil.copytree(repo / "generated", out)
    before = tree(out)
    code, _, err = cli("generate", "--params", str(f), "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and "key 'I_c'" in line and "M of (5)" in line, line
    assert tree(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["gen", "params.toml"]


# 6. Overflow in the config -----------------------------------------------------------------

@pytest.mark.parametrize(
    "toml, key",
    [
        ("[rbf]\nwidth = 1e300\n", "rbf.width"),
        ("[rbf]\nwidth = 1e-300\n", "rbf.width"),
        ("[guard]\nmu = 1e300\n", "guard.mu"),
        ("[guard]\nmu = 1e-300\n", "guard.mu"),
        ("[rbf]\nW0_low = -1e308\nW0_high = 1e308\n", "rbf.W0_low"),
        ("[rbf]\ninput_scale = [1e-300, 1, 1, 1, 1, 1]\n", "rbf.input_scale"),
        ("[kinematic]\nLambda = [1e300, 5]\n", "kinematic.Lambda"),
        ("[dynamic]\nP = 1e300\n", "dynamic.P"),
        ("[rbf]\nseed = 1" + "0" * 100 + "\n", "rbf.seed"),
        ("[rbf]\nQ = 1" + "0" * 400 + "\n", "rbf.Q"),
    ],
)
def test_6_config_overflow_is_refused(tmp_path, toml, key):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(toml)
    code, _, err = cli("generate", "--config", str(cfg), "--out", str(tmp_path / "gen"))
    line = one_error_line(err)
    assert code == 2 and str(cfg) in line and f"key '{key}'" in line, line
    assert not (tmp_path / "gen").exists()


def test_6_the_config_bounds_themselves_export_finite_c():
    """At every bound at once, the exported C has no INFINITY or NAN constant."""
    from wmr_codegen import Model
    from wmr_codegen.cexport import render_c
    from wmr_codegen.controller import config as C
    from wmr_codegen.controller.core import build_controller

    model = Model.load()
    for extreme in (
        dict(width=C.MIN_SCALE, mu=C.MIN_MU, input_scale=(C.MIN_SCALE,) * 6),
        dict(width=C.MAX_SCALE, mu=C.MAX_MU, input_scale=(C.MAX_SCALE,) * 6, H=C.MAX_GAIN, Q=C.MAX_GAIN,
             W0_low=-C.MAX_GAIN, W0_high=C.MAX_GAIN, Lambda=(C.MAX_GAIN,) * 2, K=(C.MAX_GAIN,) * 2),
    ):
        cfg = load_config().replace(W_max=0.0, **extreme)  # no projection ball: W0 spans the bounds
        files = render_c(build_controller(model, cfg), ["test"], "0" * 64)
        for name, data in files.items():
            if name.endswith((".c", ".h")):
                text = data.decode()
                assert not re.search(r"INFINITY|\bNAN\b|\binf\b|\bnan\b", text), name


def test_parameter_keys_are_the_tested_ones():
    assert set(PARAMETER_KEYS) == {"m_c", "I_c", "a", "c", "m_w", "I_w", "I_D", "b", "r"}
