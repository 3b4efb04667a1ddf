"""Property-based tests of issue 10, families 5 and 6: encodings, nesting, sizes and paths
of the three file kinds.

The sandbox (the `box` fixture), `refused` and the value strategies are in tests/_properties.py."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

from hypothesis import assume, given, settings
from hypothesis import strategies as st

from _properties import EXAMPLE1, refused, table1_with
from wmr_codegen.controller.config import load_config
from wmr_codegen.errors import InputError
from wmr_codegen.params import default_params_path
from wmr_codegen.tomlio import MAX_NESTING


# Family 5: encodings, nesting and sizes, for each of the three file kinds ------------------------

FILE_ARGS = {
    "params": lambda f, box: ["generate", "--params", str(f), "--out", str(box.outs / "generate")],
    "config": lambda f, box: ["generate", "--config", str(f), "--out", str(box.outs / "generate")],
    "scenario": lambda f, box: ["simulate", "--scenario", str(f), "--out", str(box.outs / "simulate")],
}
GOOD_TEXT = {"params": default_params_path().read_text(), "config": "[rbf]\nhidden = 20\n", "scenario": EXAMPLE1}


@given(kind=st.sampled_from(sorted(FILE_ARGS)), data=st.binary(max_size=400))
def test_random_bytes(box, kind, data):
    assume(not data.startswith(b"\xef\xbb\xbf"))
    f = box.write(f"{kind}.toml", data)
    if kind == "config":  # an empty or comment-only config is valid: every key has a default
        try:
            load_config(f)
            return
        except InputError:
            pass
    refused(box, FILE_ARGS[kind](f, box), str(f), None)


@given(
    kind=st.sampled_from(sorted(FILE_ARGS)),
    encoding=st.sampled_from(["utf-16", "utf-16-le", "utf-16-be", "utf-32", "cp1252", "latin-1"]),
    junk=st.text(alphabet="éüßøñ€", min_size=1, max_size=5),
)
def test_other_encodings(box, kind, encoding, junk):
    text = f"# {junk}\n" + GOOD_TEXT[kind]
    raw = text.encode(encoding, errors="replace")
    try:  # UTF-16 of ASCII is valid UTF-8 with NUL bytes, which TOML refuses
        assume(b"\x00" in raw or raw.decode("utf-8") is None)
    except UnicodeDecodeError:
        pass
    f = box.write(f"{kind}.toml", raw)
    refused(box, FILE_ARGS[kind](f, box), str(f), None)


@given(
    kind=st.sampled_from(sorted(FILE_ARGS)),
    shape=st.sampled_from(["array", "inline", "dotted", "mixed"]),
    depth=st.integers(MAX_NESTING + 1, 3000),
)
def test_deep_nesting(box, kind, shape, depth):
    if shape == "array":
        text = "x = " + "[" * depth + "]" * depth
    elif shape == "inline":
        text = "x = " + "{a = " * depth + "1" + "}" * depth
    elif shape == "dotted":
        text = "[" + ".".join(["t"] * min(depth, 400)) + "]\n"
    else:
        text = "x = " + "[{a = " * (depth // 2 + 1) + "1" + "}]" * (depth // 2 + 1)
    f = box.write(f"{kind}.toml", text)
    line = refused(box, FILE_ARGS[kind](f, box), str(f), None)
    assert "nested more than" in line


@given(kind=st.sampled_from(sorted(FILE_ARGS)), n=st.integers(100, 30000), element=st.sampled_from(["1.0", '"s"', "true", "[1]"]))
def test_huge_arrays_give_a_short_line(box, kind, n, element):
    key = {"params": "m_c", "config": "rbf.Q", "scenario": "initial_pose"}[kind]
    arr = "[" + ", ".join([element] * n) + "]"
    text = {
        "params": table1_with("m_c", arr),
        "config": f"[rbf]\nQ = {arr}\n",
        "scenario": EXAMPLE1.replace("initial_pose = [0.0, 0.0, 0.0]", f"initial_pose = {arr}"),
    }[kind]
    f = box.write(f"{kind}.toml", text)
    refused(box, FILE_ARGS[kind](f, box), str(f), key)


@settings(max_examples=max(5, settings.default.max_examples // 20))
@given(kind=st.sampled_from(sorted(FILE_ARGS)), extra=st.integers(1, 1 << 16))
def test_files_over_the_size_limit(box, kind, extra):
    from wmr_codegen.tomlio import MAX_TOML_BYTES

    text = GOOD_TEXT[kind]
    f = box.write(f"{kind}.toml", text + "#" * (MAX_TOML_BYTES - len(text.encode()) + extra))
    assert "larger than the limit" in refused(box, FILE_ARGS[kind](f, box), str(f), None)


# Family 6: paths ---------------------------------------------------------------------------

@given(kind=st.sampled_from(sorted(FILE_ARGS)), which=st.sampled_from(["missing", "directory", "dev", "fifo", "dangling", "loop"]),
       name=st.from_regex(r"[a-z]{1,20}", fullmatch=True))
def test_input_paths_that_are_not_files(box, kind, which, name):
    p = box.inputs / f"{which}-{name}"
    if p.is_symlink() or p.is_file():
        p.unlink()
    elif p.is_dir():
        p.rmdir()
    elif p.exists():
        os.unlink(p)
    if which == "directory":
        p.mkdir()
    elif which == "dev":
        p = Path(["/dev/zero", "/dev/null", "/dev/urandom", "/dev/full"][len(name) % 4])
    elif which == "fifo":
        os.mkfifo(p)
    elif which == "dangling":
        os.symlink(box.inputs / "nowhere", p)
    elif which == "loop":
        os.symlink(p, p)
    refused(box, FILE_ARGS[kind](p, box), str(p), None)


@given(
    command=st.sampled_from(["generate", "simulate", "reproduce"]),
    which=st.sampled_from(["file-parent", "proc", "sys", "long", "dangling", "loop", "dot", "other-kind", "foreign", "file"]),
    n=st.integers(242, 400),
    name=st.from_regex(r"[a-z]{1,12}", fullmatch=True),
)
def test_output_paths(box, command, which, n, name):
    scratch = box.root / "scratch"
    if scratch.exists():
        shutil.rmtree(scratch)
    scratch.mkdir()
    if which == "file-parent":
        (scratch / "f").write_text("x")
        out, frag = scratch / "f" / name, "not a directory"
    elif which in ("proc", "sys"):
        out, frag = Path(f"/{which}/{name}"), "pseudo-filesystem"
    elif which == "long":
        out, frag = scratch / ("x" * n), "bytes"
    elif which == "dangling":
        os.symlink(scratch / "nowhere", scratch / name)
        out, frag = scratch / name, "dangling"
    elif which == "loop":
        os.symlink(scratch / name, scratch / name)
        out, frag = scratch / name, "symbolic link"
    elif which == "dot":  # run from inside scratch: ".", ".." and "/" are all refused
        (scratch / "here").mkdir()
        out, frag = Path([".", "..", "/"][len(name) % 3]), "current directory"
    elif which == "other-kind":
        kind = {"generate": "simulate", "simulate": "generate", "reproduce": "generate"}[command]
        out, frag = box.outs / kind, "refusing to replace"
    elif which == "foreign":
        (scratch / name).mkdir()
        (scratch / name / "thesis.tex").write_text("precious")
        out, frag = scratch / name, "not a wmr-codegen output"
    else:
        (scratch / name).write_text("precious")
        out, frag = scratch / name, "not a directory"
    before = sorted(p.name for p in scratch.iterdir())
    args = {"generate": ["generate", "--quiet"], "simulate": ["simulate", "--duration", "0.01"], "reproduce": ["reproduce"]}[command]
    cwd = os.getcwd()
    os.chdir(scratch / "here" if which == "dot" else scratch)
    try:
        line = refused(box, [*args, "--out", str(out)], None, None)
    finally:
        os.chdir(cwd)
    assert frag in line, line
    assert sorted(p.name for p in scratch.iterdir()) == before
