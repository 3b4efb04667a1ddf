"""Issue 16: loading a model directory never runs code from it (wmr_codegen/model_reader.py).

A payload written into a generated model_functions.py must not run through any
route that loads a model: `simulate --model`, a sweep spec's `model` key, and the
Python API (`Model.load`, `wmr_codegen.simulate(model=...)`). Each is refused with
one line naming the file, the line and the construct, and no PWNED file appears.
Each payload is first shown to be live: the exec of the old loader (kept here, in
the test only) runs it.
"""
from __future__ import annotations

import ast
import hashlib
import json
import shutil
import types
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import wmr_codegen
from _badinput import cli, one_error_line
from wmr_codegen.errors import InputError
from wmr_codegen.model import Model, packaged_generated_dir
from wmr_codegen.model_reader import ELEMENTWISE, read_model
from wmr_codegen.params import load_params
from wmr_codegen.sim.plant import parametric_functions_from_source

PAYLOAD = 'pathlib.Path("PWNED").write_text("code ran")'
IMPORT_PAYLOAD = '__import__("pathlib").Path("PWNED").write_text("code ran")'


def _insert_after(text: str, marker: str, line: str) -> str:
    assert marker in text
    return text.replace(marker, marker + "\n" + line, 1)


# Each edit turns the generated text into one with a payload that the old exec ran.
EDITS = {
    "top": lambda t: f"import pathlib; {PAYLOAD}\n" + t,
    "function body": lambda t: _insert_after(t, '    """Build the model functions for PARAMS."""', f"    import pathlib; {PAYLOAD}"),
    "default argument": lambda t: t.replace("def build()", f"def build(_={IMPORT_PAYLOAD})"),
    "return annotation": lambda t: t.replace("def build() -> dict[str, ca.Function]:", f"def build() -> {IMPORT_PAYLOAD}:"),
    "decorator": lambda t: t.replace("def build()", f"@(lambda f: ({IMPORT_PAYLOAD}, f)[1])\ndef build()"),
    "__import__": lambda t: _insert_after(t, "    functions: dict[str, ca.Function] = {}", f"    w_ = {IMPORT_PAYLOAD}"),
    "in an expression": lambda t: t.replace("    w0 = r**2\n", f"    w0 = r**2 + 0*{IMPORT_PAYLOAD}\n", 1),
    "ca.__class__": lambda t: _insert_after(
        t, "    functions: dict[str, ca.Function] = {}",
        f'    w_ = ca.__class__.__dict__ and ca.__dict__["__builtins__"]["__import__"]("pathlib").Path("PWNED").write_text("code ran")'),
    "ca.sin.__globals__": lambda t: _insert_after(
        t, "    functions: dict[str, ca.Function] = {}",
        '    w_ = ca.sin.__globals__["__builtins__"]["__import__"]("pathlib").Path("PWNED").write_text("code ran")'),
    "lambda": lambda t: _insert_after(t, "    functions: dict[str, ca.Function] = {}", f"    w_ = (lambda: {IMPORT_PAYLOAD})()"),
    "comprehension": lambda t: _insert_after(t, "    functions: dict[str, ca.Function] = {}", f"    w_ = [{IMPORT_PAYLOAD} for _ in (1,)]"),
    "PARAMS value": lambda t: t.replace("PARAMS = {'m_c': 30.0", f"PARAMS = {{'m_c': ({IMPORT_PAYLOAD} and 30.0)", 1),
    "after build": lambda t: t + f"\nimport pathlib\n{PAYLOAD}\n",
}


def old_exec_build(text: str) -> dict[str, ca.Function]:
    """The loader before issue 16 (Model.from_source): exec the module and call build().

    dont_inherit: as Python runs the file when it is imported. The old loader inherited
    model.py's `from __future__ import annotations`, so of all the payloads here only the
    one in the return annotation needed an import of the file to run.
    """
    module = types.ModuleType("_old_wmr_model")
    exec(compile(text, "model_functions.py", "exec", dont_inherit=True), module.__dict__)  # noqa: S102 - the old path
    return module.build()


def old_exec_parametric(text: str) -> tuple[dict[str, ca.Function], tuple[str, ...]]:
    """The parametric loader before issue 16 (sim/plant.py `_rewrite`): the AST rewrite, then exec."""
    tree = ast.parse(text)
    params = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "PARAMS")
    keys = list(params)
    build = next(n for n in tree.body if isinstance(n, ast.FunctionDef))
    for stmt in build.body:
        if isinstance(stmt, ast.Assign) and isinstance(stmt.targets[0], ast.Name) and stmt.targets[0].id in params:
            if isinstance(stmt.value, (ast.Constant, ast.UnaryOp)):
                stmt.value = ast.Subscript(ast.Name("_P", ast.Load()), ast.Constant(keys.index(stmt.targets[0].id)), ast.Load())
    P = ca.SX.sym("params", len(keys))

    def function(name, ins, outs, in_names, out_names):
        return ca.Function(name, [P, *ins], outs, ["params", *in_names], out_names)

    class Fn(ast.NodeTransformer):
        def visit_Attribute(self, node):
            return ast.Name("_F", ast.Load()) if node.attr == "Function" and isinstance(node.ctx, ast.Load) and node.value.id == "ca" else node

    Fn().visit(build)
    ns = {"_P": P, "_F": function}
    exec(compile(ast.fix_missing_locations(tree), "model_functions.py", "exec"), ns)  # noqa: S102 - the old path
    return ns["build"](), tuple(keys)


def model_dir(tmp_path: Path, text: str | None = None, *, rehash: bool = True) -> Path:
    """A copy of the packaged generated/, with model_functions.py replaced by `text`.

    rehash: write the new SHA-256 into the manifest, as anyone who edits the file can.
    """
    d = tmp_path / "m"
    shutil.copytree(packaged_generated_dir(), d, ignore=shutil.ignore_patterns("__pycache__"))
    if text is not None:
        (d / "model_functions.py").write_text(text)
        if rehash:
            manifest = json.loads((d / "manifest.json").read_text())
            manifest["files"]["model_functions.py"] = hashlib.sha256(text.encode()).hexdigest()
            (d / "manifest.json").write_text(json.dumps(manifest))
    return d


GENERATED = (packaged_generated_dir() / "model_functions.py").read_text()


def sweep_spec(tmp_path: Path, model: Path) -> Path:
    spec = tmp_path / "spec.toml"
    spec.write_text(f'scenario = "example1"\nmodel = "{model}"\nduration = 0.1\nruns = 2\n[[controller]]\nname = "p"\n'
                    "[success]\nmax_abs_e = 1.0\nmax_abs_tau = 30.0\n")
    return spec


def _route(route: str, d: Path, tmp_path: Path) -> str:
    """Load the model of `d` through one route; the refusal's message (one line)."""
    if route == "simulate --model":
        code, _, err = cli("simulate", "--model", str(d), "--duration", "0.1", "--no-plots", "--out", str(tmp_path / "run"))
        assert code == 2
        return one_error_line(err)
    if route == "sweep spec":
        code, _, err = cli("sweep", "--spec", str(sweep_spec(tmp_path, d)), "--no-progress", "--out", str(tmp_path / "sw"))
        assert code == 2 and not (tmp_path / "sw").exists()
        return one_error_line(err)
    with pytest.raises(InputError) as exc:
        if route == "Model.load":
            Model.load(d)
        else:
            wmr_codegen.simulate("example1", model=d, duration=0.1)
    assert "\n" not in str(exc.value)
    return str(exc.value)


@pytest.mark.parametrize("route", ["simulate --model", "sweep spec", "Model.load", "wmr_codegen.simulate"])
@pytest.mark.parametrize("edit", sorted(EDITS))
def test_a_payload_never_runs_and_is_refused_naming_file_line_and_construct(tmp_path, monkeypatch, edit, route):
    text = EDITS[edit](GENERATED)
    live = tmp_path / "live"
    live.mkdir()
    monkeypatch.chdir(live)
    old_exec_build(text)
    assert (live / "PWNED").read_text() == "code ran"  # the payload is live: the old loader ran it
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    d = model_dir(tmp_path, text)
    line = _route(route, d, tmp_path)
    assert "model_functions.py: line " in line and "refused, nothing in the file was run" in line, line
    assert sorted(tmp_path.rglob("PWNED*")) == [live / "PWNED"]


@pytest.mark.parametrize("route", ["simulate --model", "sweep spec", "Model.load", "wmr_codegen.simulate"])
def test_an_edit_the_manifest_does_not_know_is_refused_naming_the_file(tmp_path, monkeypatch, route):
    monkeypatch.chdir(tmp_path)
    d = model_dir(tmp_path, EDITS["top"](GENERATED), rehash=False)
    line = _route(route, d, tmp_path)
    assert "model_functions.py: differs from the SHA-256 its manifest lists" in line, line
    assert not (tmp_path / "PWNED").exists()


@pytest.mark.parametrize(
    "change, named",
    [
        (lambda d: (d / "c" / "main.c").write_text("int main(void) { return 1; }\n"), "c/main.c: differs from the SHA-256"),
        (lambda d: (d / "model_report.md").unlink(), "model_report.md: cannot read"),
        (lambda d: _manifest(d, lambda m: m.pop("files")), "manifest.json: key 'files': does not list model_functions.py"),
        (lambda d: _manifest(d, lambda m: m["files"].pop("model_functions.py")), "key 'files': does not list"),
        (lambda d: _manifest(d, lambda m: m["files"].update({"../../etc/passwd": "0" * 64})), "key 'files.../../etc/passwd'"),
        (lambda d: _manifest(d, lambda m: m.update(kind="simulate")), "not the manifest of a directory written by"),
        (lambda d: (d / "manifest.json").write_text("{"), "unreadable manifest"),
    ],
)
def test_the_manifest_is_checked_on_load(tmp_path, change, named):
    d = model_dir(tmp_path)
    Model.load(d)
    change(d)
    with pytest.raises(InputError, match=None) as exc:
        Model.load(d)
    assert named in str(exc.value), exc.value


def _manifest(d: Path, edit) -> None:
    m = json.loads((d / "manifest.json").read_text())
    edit(m)
    (d / "manifest.json").write_text(json.dumps(m))


@pytest.mark.parametrize(
    "edit, construct",
    [
        (lambda t: t.replace("    w0 = r**2\n", "    w0 = undefined_name**2\n", 1), "Name `undefined_name`"),
        (lambda t: t.replace("v_L = B_v[1]", "v_L = B_v[7]", 1), "Subscript `B_v[7]`"),
        (lambda t: t.replace("ca.SX.sym('v', 2)", "ca.SX.sym('v', 1000000000)", 1), "Call `ca.SX.sym('v', 1000000000)`"),
        (lambda t: t.replace("    w0 = r**2\n", "    w0 = r**2 + 9**9**9\n", 1), "cannot be evaluated"),
        (lambda t: t.replace("    w0 = r**2\n", "    w0 = r**2 + 1/0\n", 1), "cannot be evaluated (ZeroDivisionError"),
        (lambda t: t.replace("    w0 = r**2\n", "    w0 = r**2 + 1e300**2\n", 1), "cannot be evaluated (OverflowError"),
        (lambda t: t.replace("    w0 = r**2\n", "    w0 = r**2 + (-8.0)**0.5\n", 1), "complex"),
        (lambda t: t.replace("    w0 = r**2\n", "    w0 = " + "-" * 300 + "r\n", 1), "levels of nesting"),
        (lambda t: t.replace("    w0 = r**2\n", "    w0 = " + "-" * 5000 + "r\n", 1), "cannot be parsed (RecursionError"),
        (lambda t: t.replace("def build()", "def build(_=" + "-" * 900 + "1)"), "def build() -> dict[str, ca.Function]"),
        (lambda t: t.replace("    m_c = 30.0\n", "    m_c = 31.0\n"), "to its value in PARAMS"),
        (lambda t: t.replace("ca.cos(", "ca.exp(", 1), "Call `ca.exp("),
        (lambda t: t.replace("'M', [], [M_out]", "'M', [], [w5]", 1), "one output made by ca.reshape"),
        (lambda t: t.replace("import casadi as ca", "import numpy as ca"), "Import `import numpy as ca`"),
        (lambda t: t + "\0", "null bytes"),
        (lambda t: t.replace("    w0 = r**2\n", "    w0 = r**2 +\n", 1), "not valid Python"),
    ],
)
def test_anything_but_the_generated_shapes_is_one_line(edit, construct):
    with pytest.raises(InputError) as exc:
        read_model(edit(GENERATED), "m/model_functions.py").build()
    message = str(exc.value)
    assert message.startswith("m/model_functions.py: ") and construct in message and "\n" not in message, message
    assert len(message) < 700


def test_the_allowed_casadi_calls_are_exactly_those_generated_uses():
    """The table of model_reader is derived from what derive/emit.py writes, nothing more."""
    used = {n.attr for n in ast.walk(ast.parse(GENERATED)) if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
            and n.value.id == "ca"}
    assert used - {"Function", "SX", "reshape", "vertcat"} == set(ELEMENTWISE)


def _equal_functions(new: dict[str, ca.Function], old: dict[str, ca.Function], seed: int = 0) -> None:
    assert sorted(new) == sorted(old)
    rng = np.random.default_rng(seed)
    for name in new:
        assert new[name].serialize() == old[name].serialize(), name  # the same expression graph
        for _ in range(10):
            args = [rng.standard_normal(new[name].size_in(i)) for i in range(new[name].n_in())]
            for a, b in zip(new[name].call(args), old[name].call(args)):
                assert np.array_equal(np.array(a), np.array(b)), name


def test_packaged_generated_loads_bit_identically_to_the_old_exec_path():
    model = Model.load()
    _equal_functions(model.functions, old_exec_build(GENERATED))
    new, keys = parametric_functions_from_source(GENERATED, "packaged")
    old, old_keys = old_exec_parametric(GENERATED)
    assert keys == old_keys
    _equal_functions(new, old)


@pytest.mark.parametrize("changes", [{"a": -0.2}, {"a": -1.0}, {"a": -0.0}, {"a": 0.0, "m_c": 42.5, "r": 0.17, "b": 0.32}])
def test_freshly_generated_modules_load_bit_identically_to_the_old_exec_path(derived, changes):
    from derive.emit import casadi_module_source
    from wmr_codegen.generate import header_lines, inputs_hash

    params = {**load_params(), **changes}
    text = casadi_module_source(derived, params, header_lines(params, inputs_hash(params), "CasADi functions of the WMR model"))
    model = Model.from_source(text, Path("fresh"))
    assert model.params == params and str(model.params["a"]) == str(changes["a"])  # -0.0 keeps its sign
    _equal_functions(model.functions, old_exec_build(text))
    new, _ = parametric_functions_from_source(text, "fresh")
    old, _ = old_exec_parametric(text)
    _equal_functions(new, old)


def test_generate_with_a_negative_a_writes_a_model_that_loads_and_runs(tmp_path):
    """Before issue 16 this failed with 'build() does not assign each parameter once as a constant'."""
    p = tmp_path / "p.toml"
    p.write_text((Path(wmr_codegen.__file__).parent / "data" / "table1.toml").read_text().replace("a = 0.2 ", "a = -0.2 "))
    code, _, err = cli("generate", "--params", str(p), "--out", str(tmp_path / "gen"), "--quiet")
    assert code == 0, err
    model = Model.load(tmp_path / "gen")
    assert model.params["a"] == -0.2
    run = wmr_codegen.simulate("example1", model=tmp_path / "gen", duration=0.2)
    assert run.summary["finished"]  # 0.2 s of transient: it runs, it does not track yet
