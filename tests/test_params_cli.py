"""Parameter validation: one line on stderr, exit 2, nothing written."""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from wmr_codegen.cli import main
from wmr_codegen.params import PARAMETER_KEYS, default_params_path, load_params


def tree_digest(d: Path) -> dict[str, str]:
    return {p.relative_to(d).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.rglob("*")) if p.is_file()}


def test_default_table_1():
    p = load_params()
    assert tuple(p) == PARAMETER_KEYS
    assert p["m_c"] == 30.0 and p["c"] == 0.5 and p["r"] == 0.15


def test_table_file_documents_every_unit():
    for line in default_params_path().read_text().splitlines():
        if "=" in line and not line.startswith("#"):
            assert "#" in line, f"no unit comment: {line}"


BAD_CASES = [
    ("m_c = 30.0\n", "m_c", "unknown key", lambda t: t.replace("r = 0.15", "r = 0.15\nwheel_count = 2")),
    ("", "I_w", "missing", lambda t: "\n".join(l for l in t.splitlines() if not l.startswith("I_w"))),
    ("", "b", "not a number", lambda t: t.replace("b = 0.3", 'b = "0.3"')),
    ("", "b", "not a number", lambda t: t.replace("b = 0.3", "b = true")),
    ("", "r", "not finite", lambda t: t.replace("r = 0.15", "r = inf")),
    ("", "r", "not finite", lambda t: t.replace("r = 0.15", "r = nan")),
    ("", "m_c", "must be positive", lambda t: t.replace("m_c = 30.0", "m_c = -30.0")),
    ("", "I_D", "must be positive", lambda t: t.replace("I_D = 0.005", "I_D = 0")),
]


@pytest.mark.parametrize("case", range(len(BAD_CASES)))
def test_bad_parameter_file_is_one_line_exit_2_and_writes_nothing(case, tmp_path, capsys, repo):
    _, key, reason, edit = BAD_CASES[case]
    if reason == "unknown key":
        key = "wheel_count"
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(default_params_path().read_text()))
    out = tmp_path / "out"
    shutil.copytree(repo / "generated", out)
    before = tree_digest(out)
    code = main(["generate", "--params", str(bad), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert str(bad) in err and f"'{key}'" in err and reason in err, err
    assert tree_digest(out) == before


def test_unparsable_toml_and_missing_file(tmp_path, capsys):
    bad = tmp_path / "broken.toml"
    bad.write_text("m_c = = 3\n")
    assert main(["generate", "--params", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "broken.toml" in err and "not valid TOML" in err and len(err.splitlines()) == 1
    assert main(["generate", "--params", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "nope.toml" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_negative_offset_a_is_allowed(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(default_params_path().read_text().replace("a = 0.2", "a = -0.1"))
    assert load_params(f)["a"] == -0.1


def test_refuses_to_replace_a_foreign_directory(tmp_path, capsys):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("precious")
    assert main(["generate", "--out", str(foreign), "--quiet"]) == 2
    assert "not a wmr-codegen output directory" in capsys.readouterr().err
    assert (foreign / "thesis.tex").read_text() == "precious"


def test_unknown_cli_option_is_rejected(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["generate", "--parms", "x"])
    assert exc.value.code == 2
