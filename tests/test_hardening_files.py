"""Issue 10, input files: a scenario plant that is not a table, files that are not files, nesting,
sizes, long arrays, control characters and a BOM. Each ends in one line and exit 2."""
from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from _badinput import MAX_TOML_BYTES, TABLE1, cli, one_error_line, params_file
from wmr_codegen.errors import InputError
from wmr_codegen.params import load_params
from wmr_codegen.tomlio import read_toml


# 4. Scenario plant --------------------------------------------------------------------

@pytest.mark.parametrize("plant", ["5", "true", "[1, 2]", '"s"', "1979-05-27"])
def test_4_scenario_plant_that_is_not_a_table(tmp_path, plant):
    sc = tmp_path / "sc.toml"
    sc.write_text(f"duration = 1\ninitial_pose = [0, 0, 0]\nslip = {{}}\nplant = {plant}\n[target.x]\noffset = 1\n[target.y]\n")
    code, _, err = cli("simulate", "--scenario", str(sc), "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and "key 'plant'" in line and "must be a table" in line, line
    assert "plant.s" not in line


# 7. Files that are not files ------------------------------------------------------------------

def _finishes(fn, seconds: float = 20.0):
    """Run fn in a daemon thread; fail (instead of hanging the suite) if it blocks."""
    box: dict = {}

    def target():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            box["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), "blocked"
    return box


@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "directory", "dev_null"])
def test_7_only_regular_files_are_read_and_nothing_blocks(tmp_path, kind):
    path = {"dev_zero": Path("/dev/zero"), "dev_null": Path("/dev/null"), "directory": tmp_path}.get(kind)
    if kind == "fifo":
        path = tmp_path / "fifo"
        os.mkfifo(path)
    box = _finishes(lambda: read_toml(path))
    assert isinstance(box.get("error"), InputError), box
    assert str(path) in str(box["error"])
    box = _finishes(lambda: cli("generate", "--params", str(path), "--out", str(tmp_path / "gen")))
    code, _, err = box["value"]
    assert code == 2 and str(path) in one_error_line(err)


@pytest.mark.parametrize(
    "text",
    ["a = " + "[" * 5000 + "]" * 5000, "a = " + "{b = " * 3000 + "1" + "}" * 3000, "[" + ".".join(["t"] * 40) + "]\n"],
    ids=["arrays", "inline-tables", "dotted-header"],
)
def test_7_deep_nesting_is_one_line(tmp_path, text):
    f = tmp_path / "deep.toml"
    f.write_text(text)
    code, _, err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    line = one_error_line(err)
    assert code == 2 and "nested more than" in line


def test_7_size_limit(tmp_path):
    from wmr_codegen import tomlio

    assert tomlio.MAX_TOML_BYTES == MAX_TOML_BYTES
    f = tmp_path / "big.toml"
    f.write_text(TABLE1 + "#" * (MAX_TOML_BYTES - len(TABLE1.encode()) + 1))
    assert f.stat().st_size == MAX_TOML_BYTES + 1
    code, _, err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    assert code == 2 and "larger than the limit" in one_error_line(err)
    f.write_text(TABLE1 + "#" * (MAX_TOML_BYTES - len(TABLE1.encode()) - 1))
    assert load_params(f) == load_params()


# 12. Minor ---------------------------------------------------------------------------------------------

def test_12_a_20000_element_array_gives_a_short_line(tmp_path):
    f = params_file(tmp_path, m_c="[" + ", ".join(["1.0"] * 20000) + "]")
    code, _, err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    line = one_error_line(err)
    assert code == 2 and "key 'm_c'" in line and "chars]" in line


def test_12_control_characters_in_a_key_stay_on_one_line(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(TABLE1 + '"evil\\nkey\\u001b[31m" = 1\n')
    code, _, err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    assert code == 2 and "unknown key" in one_error_line(err) and "\x1b" not in err


def test_12_utf8_bom_is_accepted(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + TABLE1.encode())
    assert load_params(f) == load_params()
