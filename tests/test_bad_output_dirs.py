"""--out of every command: one command never replaces another's output, and `pil` checks its
--out before it builds or starts QEMU, as `simulate` does. Each refusal is one line, exit 2,
and leaves the directory exactly as it was."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from _badinput import cli, one_error_line, tree

KINDS = ("generate", "simulate", "reproduce", "sweep", "frontier", "pil")
# Each command's cheapest invocation; --out is appended.
COMMANDS = {
    "generate": ["generate", "--quiet"],
    "simulate": ["simulate", "--duration", "0.01", "--no-plots"],
    "reproduce": ["reproduce"],
    "sweep": ["sweep", "--spec", "robustness", "--runs", "3"],
    "frontier": ["frontier"],
    "pil": ["pil", "--duration", "0.01"],
}


def an_output_of(kind: str, d: Path) -> Path:
    """A directory as `kind` leaves it, to the output check: our manifest of that kind and a file it lists."""
    d.mkdir()
    (d / "result.txt").write_text(f"what {kind} wrote\n")
    import hashlib

    digest = hashlib.sha256((d / "result.txt").read_bytes()).hexdigest()
    (d / "manifest.json").write_text(json.dumps({"generator": "wmr-codegen", "kind": kind, "files": {"result.txt": digest}}))
    return d


@pytest.fixture
def nothing_runs(monkeypatch):
    """PIL's toolchain check, its run and its build fail the test if they are reached."""
    import wmr_codegen.pil.run as pil_run
    import wmr_codegen.pil.toolchain as toolchain

    def reached(*args, **kwargs):
        raise AssertionError("the PIL build or run started before --out was checked")

    monkeypatch.setattr(toolchain, "require_tools", reached)
    monkeypatch.setattr(pil_run, "run_pil", reached)
    monkeypatch.setattr(pil_run, "pil_closed_loop", reached)


@pytest.mark.parametrize("other", [k for k in KINDS if k != "pil"])
def test_pil_refuses_another_commands_output_before_running(tmp_path, nothing_runs, other):
    out = an_output_of(other, tmp_path / "theirs")
    before = tree(tmp_path)
    code, _, err = cli(*COMMANDS["pil"], "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and str(out) in line and f"'{other}' output, not a 'pil' one" in line, line
    assert tree(tmp_path) == before


@pytest.mark.parametrize("target, fragment", [("/proc/wmr", "pseudo-filesystem"), ("/sys/wmr", "pseudo-filesystem")])
def test_pil_checks_out_before_the_toolchain_build_and_qemu(tmp_path, nothing_runs, target, fragment):
    code, _, err = cli(*COMMANDS["pil"], "--out", target)
    line = one_error_line(err)
    assert code == 2 and target in line and fragment in line, line


def test_pil_checks_an_unwritable_parent_first(tmp_path, nothing_runs):
    (tmp_path / "afile").write_text("x")
    code, _, err = cli(*COMMANDS["pil"], "--out", str(tmp_path / "afile" / "out"))
    assert code == 2 and "is not a directory" in one_error_line(err)


def test_run_pil_refuses_another_commands_output_before_building(tmp_path, monkeypatch):
    """The Python API too: run_pil checks its out_dir before the cross build."""
    import wmr_codegen.pil.run as pil_run
    from wmr_codegen import Model
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.errors import InputError
    from wmr_codegen.sim.scenario import load_scenario

    def reached(*args, **kwargs):
        raise AssertionError("run_pil started the build before checking out_dir")

    monkeypatch.setattr(pil_run, "pil_closed_loop", reached)
    out = an_output_of("generate", tmp_path / "model")
    before = tree(tmp_path)
    model = Model.load()
    with pytest.raises(InputError, match="'generate' output, not a 'pil' one"):
        pil_run.run_pil(model, build_controller(model, load_config()), load_scenario("example1"), out)
    assert tree(tmp_path) == before


@pytest.mark.parametrize("command, other", [(c, o) for c in KINDS if c != "pil" for o in KINDS if o != c])
def test_no_command_replaces_another_commands_output(tmp_path, command, other):
    """The audit of every command that writes --out: each refuses each other kind, before it computes."""
    out = an_output_of(other, tmp_path / "theirs")
    before = tree(tmp_path)
    code, _, err = cli(*COMMANDS[command], "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and str(out) in line and f"'{other}' output" in line, line
    assert tree(tmp_path) == before


def test_the_output_check_has_no_any_kind():
    """check_output_dir and write_directory_atomically take the writing command's kind: no default that
    accepts every kind of output (the way `pil` replaced a model directory)."""
    import inspect

    from wmr_codegen import fsutil

    for fn in (fsutil.check_output_dir, fsutil.write_directory_atomically):
        assert inspect.signature(fn).parameters["kind"].default is inspect.Parameter.empty, fn.__name__
