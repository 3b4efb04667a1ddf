"""Issue 10, output directories: --out paths, a symlinked directory, leftovers of SIL runs, and one
kind of output never replacing another. Nothing already written is lost."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from _badinput import cli, one_error_line, tree
from wmr_codegen.cli.common import EXIT_NOT_TRACKING


# 8. --out paths -----------------------------------------------------------------------------------

def _without_root_powers() -> list[str]:
    """A command prefix under which file permissions apply: root without CAP_DAC_OVERRIDE."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: permissions cannot be tested")
    return [setpriv, "--bounding-set=-dac_override,-dac_read_search"]


@pytest.mark.parametrize(
    "make, fragment",
    [
        (lambda d: (d / "afile").write_text("x") and d / "afile" / "out", "is not a directory"),
        (lambda d: Path("/proc/x"), "pseudo-filesystem"),
        (lambda d: Path("/sys/x"), "pseudo-filesystem"),
        (lambda d: d / ("n" * 300), "at most"),
        (lambda d: d / ("n" * 250), "temporary sibling"),
        (lambda d: (os.symlink(d / "nowhere", d / "dangling"), d / "dangling")[1], "dangling symbolic link"),
        (lambda d: (os.symlink(d / "loop", d / "loop"), d / "loop")[1], "symbolic link"),
        (lambda d: Path("."), "current directory"),
        (lambda d: Path(".."), "current directory"),
        (lambda d: Path("/"), "current directory"),
        (lambda d: (d / "f.txt").write_text("x") and d / "f.txt", "not a directory"),
    ],
    ids=["file-as-parent", "proc", "sys", "300-chars", "250-chars", "dangling-link", "link-loop", "dot", "dotdot", "root", "a-file"],
)
@pytest.mark.parametrize("command", ["simulate", "generate"])
def test_8_out_paths_are_one_line_exit_2(tmp_path, monkeypatch, make, fragment, command):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    target = make(work)
    before = tree(tmp_path)
    args = ["simulate", "--duration", "0.01", "--no-plots"] if command == "simulate" else ["generate", "--quiet"]
    code, _, err = cli(*args, "--out", str(target))
    line = one_error_line(err)
    assert code == 2 and fragment in line, line
    assert tree(tmp_path) == before


def _run_without_root_powers(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*_without_root_powers(), sys.executable, "-m", "wmr_codegen.cli", *args],
        cwd=cwd, capture_output=True, text=True, timeout=120,
    )


def test_8_unwritable_parent_and_unreadable_existing_directory():
    """Permissions mean nothing to root, so as root the command runs without CAP_DAC_OVERRIDE."""
    base = Path(tempfile.mkdtemp(prefix="wmr-perm-", dir="/tmp"))
    try:
        os.chmod(base, 0o755)
        locked = base / "locked"
        locked.mkdir(mode=0o555)
        os.chmod(locked, 0o555)
        unreadable = base / "unreadable"
        unreadable.mkdir()
        (unreadable / "thesis.tex").write_text("precious")
        os.chmod(unreadable, 0o000)
        for out, fragment in ((locked / "out", "no write permission"), (unreadable, "cannot be read")):
            proc = _run_without_root_powers(["generate", "--quiet", "--out", str(out)], base)
            assert proc.returncode == 2, proc.stderr
            assert fragment in one_error_line(proc.stderr)
        os.chmod(unreadable, 0o700)
        assert (unreadable / "thesis.tex").read_text() == "precious"
        assert sorted(p.name for p in base.iterdir()) == ["locked", "unreadable"]
        assert list(locked.iterdir()) == []
    finally:
        for d in (base / "unreadable", base / "locked"):
            if d.exists():
                os.chmod(d, 0o700)
        shutil.rmtree(base)


# 9. A symlink to a directory ------------------------------------------------------------------------

def test_9_symlink_to_a_directory_is_followed_and_never_renamed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("real").mkdir()
    os.symlink("real", "lnk")
    for run in range(2):  # the second replaces the first output, through the link
        code, _, err = cli("simulate", "--duration", "0.01", "--no-plots", "--out", "lnk")
        assert code == EXIT_NOT_TRACKING, err  # 10 ms do not track; written all the same
        assert os.path.islink("lnk") and os.readlink("lnk") == "real"
        assert (tmp_path / "real" / "summary.json").is_file()
        assert sorted(os.listdir(tmp_path)) == ["lnk", "real"], os.listdir(tmp_path)
    from wmr_codegen.fsutil import check_output_dir

    assert check_output_dir(Path("lnk"), "simulate") == (tmp_path / "real").resolve()


# 10. Leftovers ---------------------------------------------------------------------------------------

@pytest.fixture
def private_tmpdir(tmp_path, monkeypatch):
    d = tmp_path / "TMPDIR"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    monkeypatch.setenv("TMPDIR", str(d))
    return d


def _sil_leftovers(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.name.startswith("wmr-sil-"))


def test_10_sil_scratch_directory_is_removed(tmp_path, private_tmpdir):
    code, _, err = cli("simulate", "--controller-impl", "c", "--duration", "0.005", "--no-plots", "--out", str(tmp_path / "run"))
    assert code == EXIT_NOT_TRACKING, err  # 5 ms do not track; the run itself went through
    assert _sil_leftovers(private_tmpdir) == []


def test_10_sil_scratch_directory_is_removed_when_the_run_fails(tmp_path, private_tmpdir, monkeypatch):
    import wmr_codegen.cbuild as cbuild

    def no_compiler() -> str:
        raise cbuild.CompileError("no C compiler (cc, gcc or clang) on PATH")

    monkeypatch.setattr(cbuild, "compiler", no_compiler)
    monkeypatch.setattr(cbuild, "compile_shared", lambda *a, **k: no_compiler())
    code, _, err = cli("simulate", "--controller-impl", "c-float", "--duration", "0.005", "--no-plots", "--out", str(tmp_path / "run"))
    assert code == 1 and "no C compiler" in err and "Traceback" not in err, err
    assert _sil_leftovers(private_tmpdir) == []
    assert not (tmp_path / "run").exists()


# 11. One kind never replaces another ------------------------------------------------------------------

def _fake_output(d: Path, kind: str | None) -> dict[str, str]:
    d.mkdir()
    manifest = {"generator": "wmr-codegen", **({"kind": kind} if kind else {})}
    (d / "manifest.json").write_text(json.dumps(manifest))
    (d / "precious.csv").write_text("1,2,3\n")
    return tree(d)


@pytest.mark.parametrize(
    "have, command",
    [("simulate", "generate"), ("reproduce", "generate"), ("generate", "simulate"), ("reproduce", "simulate"),
     (None, "simulate"), ("simulate", "reproduce"), ("generate", "reproduce")],
)
def test_11_kind_mismatch_is_refused(tmp_path, have, command):
    out = tmp_path / "out"
    before = _fake_output(out, have)
    args = {"generate": ["generate", "--quiet"], "simulate": ["simulate", "--duration", "0.01"], "reproduce": ["reproduce"]}[command]
    code, _, err = cli(*args, "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and f"'{have or 'generate'}' output" in line and f"not a '{command}' one" in line, line
    assert tree(out) == before


def test_11_same_kind_is_replaced(tmp_path):
    out = tmp_path / "out"
    _fake_output(out, "simulate")
    code, _, err = cli("simulate", "--duration", "0.01", "--no-plots", "--out", str(out))
    assert code == EXIT_NOT_TRACKING, err
    assert not (out / "precious.csv").exists() and json.loads((out / "manifest.json").read_text())["kind"] == "simulate"


def test_11_generate_writes_its_kind(repo):
    assert json.loads((repo / "generated" / "manifest.json").read_text())["kind"] == "generate"
