"""The Python API checks what the command line checks, and no option is silently ignored."""
from __future__ import annotations

import json
import math

import pytest

import wmr_codegen
from wmr_codegen.cli import main
from wmr_codegen.cli.common import EXIT_NOT_TRACKING
from wmr_codegen.errors import InputError


@pytest.mark.parametrize(
    "kwargs,key",
    [
        ({"tau_max": -1.0}, "tau_max"),
        ({"slip_scale": math.nan}, "slip_scale"),
        ({"rate": 0.0}, "rate"),
        ({"noise": (1e-3, -1.0, 0.0)}, "noise"),
        ({"params": {**wmr_codegen.Model.load().params, "m_c": -36.0}}, "m_c"),
        ({"params": {"m_c": 30.0}}, "I_c"),  # a missing key
    ],
)
def test_python_simulate_rejects_what_the_command_line_rejects(kwargs, key):
    with pytest.raises(InputError) as err:
        wmr_codegen.simulate("example1", duration=0.01, **kwargs)
    assert f"'{key}'" in str(err.value)


@pytest.mark.parametrize(
    "argv,option",
    [
        (["--mode", "continuous", "--controller-impl", "c-float"], "--controller-impl"),
        (["--mode", "continuous", "--rate", "100"], "--rate"),
        (["--integrator", "idas"], "--integrator"),
    ],
)
def test_simulate_refuses_an_option_its_mode_would_ignore(tmp_path, capsys, argv, option):
    out = tmp_path / "o"
    assert main(["simulate", "--duration", "0.1", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"'{option}'" in err
    assert not out.exists()


def test_a_simulate_run_records_what_it_ran(tmp_path, capsys):
    out = tmp_path / "o"
    # 0.2 s of transient does not track: exit 3, the output written all the same
    assert main(["simulate", "--duration", "0.2", "--no-plots", "--controller", "linear", "--out", str(out)]) == EXIT_NOT_TRACKING
    inputs = json.loads((out / "manifest.json").read_text())["inputs"]
    assert inputs["controller"] == "linear" and inputs["mode"] == "sampled"
    assert "controller_smooth.toml" in inputs["config"] and inputs["scenario"].endswith("example1.toml")


@pytest.mark.parametrize("options, kwargs", [(["--controller-impl", "c-float"], {"controller_impl": "c-float"}),
                                             (["--mode", "continuous"], {"mode": "continuous"})],
                         ids=["sil-c-float", "continuous"])
def test_the_python_simulate_runs_every_executor_the_command_line_does(tmp_path, options, kwargs):
    """One way in: wmr_codegen.simulate takes controller_impl and mode, and gives the command line's figures."""
    import json

    import wmr_codegen
    from wmr_codegen.cli import main

    out = tmp_path / "run"
    code = main(["simulate", "--scenario", "example1", "--duration", "0.3", "--tau-max", "30", "--no-plots", "--out", str(out),
                 *options])
    cli_summary = json.loads((out / "summary.json").read_text())
    run = wmr_codegen.simulate("example1", duration=0.3, tau_max=30, **kwargs)
    assert code == wmr_codegen.cli.common.exit_status(run.summary["status"])
    for key in ("status", "steady_state_max_abs_e", "max_abs_tau", "tau_variation"):
        assert run.summary[key] == cli_summary[key], key
    assert run.result.mode == cli_summary.get("mode", run.result.mode)


def test_the_parametric_inputs_are_refused_on_the_other_executors():
    import wmr_codegen
    from wmr_codegen.errors import InputError

    with pytest.raises(InputError, match="key 'noise'"):
        wmr_codegen.simulate("example1", controller_impl="c", noise=(1e-3, 0.0, 0.0))
    with pytest.raises(InputError, match="key 'controller_impl'"):
        wmr_codegen.simulate("example1", controller_impl="fortran")
