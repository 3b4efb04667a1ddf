"""Path-valued options and spec keys: an empty string is not the current directory, and a spec key
whose file is a directory, a device or a link to one is named by the spec and the key (not by
/dev/zero). Each is one line, exit 2, nothing written."""
from __future__ import annotations

import os

import pytest

from _badinput import cli, one_error_line, tree
from test_sweep_limits import refused, spec_file

# Every FILE, DIR or NAME|FILE option of every command, with the rest of a command that would run.
OPTIONS = [
    ("simulate", "--sensors"), ("simulate", "--scenario"), ("simulate", "--config"), ("simulate", "--model"),
    ("simulate", "--params"), ("simulate", "--out"),
    ("generate", "--params"), ("generate", "--config"), ("generate", "--out"),
    ("pil", "--sensors"), ("pil", "--scenario"), ("pil", "--config"), ("pil", "--out"),
    ("sweep", "--spec"), ("sweep", "--out"), ("frontier", "--out"), ("reproduce", "--out"),
]
REST = {"simulate": ["--duration", "0.01", "--no-plots"], "generate": ["--quiet"], "pil": ["--duration", "0.01"],
        "sweep": ["--spec", "robustness"], "frontier": [], "reproduce": []}


@pytest.mark.parametrize("command, option", OPTIONS, ids=[f"{c}{o}" for c, o in OPTIONS])
def test_an_empty_path_option_is_refused_by_name(tmp_path, monkeypatch, command, option):
    monkeypatch.chdir(tmp_path)
    args = [] if option == "--spec" else list(REST[command])  # sweep's other runnable part is --spec itself
    if option != "--out":
        args += ["--out", "run"]
    before = tree(tmp_path)
    code, _, err = cli(command, *args, option, "")
    line = one_error_line(err)
    assert code == 2 and f"command line: key '{option}': is empty" in line, line
    assert tree(tmp_path) == before


def _zero_link(tmp_path):
    os.symlink("/dev/zero", tmp_path / "zero.toml")
    return "zero.toml"


def _a_directory(tmp_path):
    (tmp_path / "adir").mkdir()
    return "adir"


def _link_to_a_directory(tmp_path):
    (tmp_path / "real").mkdir()
    os.symlink("real", tmp_path / "dirlink")
    return "dirlink"


@pytest.mark.parametrize("make, says", [
    (lambda d: "", "is empty"),
    (_zero_link, "'zero.toml' (a link to /dev/zero) is not a regular file"),
    (lambda d: "/dev/zero", "'/dev/zero' is not a regular file"),
    (_a_directory, "'adir' is a directory"),
    (_link_to_a_directory, "'dirlink' (a link to"),
], ids=["empty", "link-to-dev-zero", "dev-zero", "directory", "link-to-directory"])
@pytest.mark.parametrize("key", ["sensors", "scenario", "controller[0].config"])
def test_a_spec_key_that_is_not_a_file_names_the_spec_and_the_key(tmp_path, make, says, key):
    value = make(tmp_path)
    if key == "sensors":
        spec = spec_file(tmp_path, sensors=f'"{value}"')
    elif key == "scenario":
        spec = spec_file(tmp_path, scenario=f'"{value}"')
    else:
        spec = tmp_path / "spec.toml"
        spec.write_text(f'scenario = "example1"\nruns = 4\nduration = 1.0\n[[controller]]\nname = "p"\nconfig = "{value}"\n'
                        "[success]\nmax_abs_e = 1.0\nmax_abs_tau = 30.0\n")
    line = refused(tmp_path, spec, key)
    assert line.startswith(f"wmr-codegen: error: {spec}: key '{key}': ") and says in line, line


def test_an_empty_spec_model_is_refused_by_name(tmp_path):
    line = refused(tmp_path, spec_file(tmp_path, model='""'), "model")
    assert "(got '')" in line


def test_a_sensors_option_that_links_to_a_device_names_the_link(tmp_path):
    link = tmp_path / "zero.toml"
    os.symlink("/dev/zero", link)
    code, _, err = cli("simulate", "--sensors", str(link), "--duration", "0.01", "--no-plots", "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and f"error: {link}: not a regular file" in line, line
