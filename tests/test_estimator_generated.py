"""generated/estimator_functions.py: in the manifest, byte-identical on regeneration, under
`generate --check`, and read by a reader that evaluates only the emitted shapes."""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from derive.estimator_emit import estimator_module_source
from derive.kinematics import solve_slip_kinematics
from wmr_codegen import Model
from wmr_codegen.cli import main
from wmr_codegen.controller.config import load_config
from wmr_codegen.errors import InputError
from wmr_codegen.estimator.functions import MODULE, SIGNATURES, from_source, load_functions
from wmr_codegen.estimator.reader import read_builder
from wmr_codegen.generate import header_lines, inputs_hash, render_all, write_rendered
from wmr_codegen.params import load_params


def test_the_estimator_module_is_in_the_manifest_with_its_hash(repo):
    manifest = json.loads((repo / "generated" / "manifest.json").read_text())
    data = (repo / "generated" / MODULE).read_bytes()
    assert manifest["files"][MODULE] == hashlib.sha256(data).hexdigest()


def test_the_estimator_module_regenerates_byte_identical(repo):
    params = load_params()
    header = header_lines(params, inputs_hash(params), "CasADi functions of the WMR's EKFs (derive/estimator.py)")
    one = estimator_module_source(solve_slip_kinematics(), params, header)
    two = estimator_module_source(solve_slip_kinematics(), params, header)
    assert one == two
    assert one.encode() == (repo / "generated" / MODULE).read_bytes()


@pytest.mark.slow  # a full derivation; test_generated's --check diff test covers the mechanism by default
def test_check_fails_with_a_diff_on_a_stale_estimator_module(tmp_path, capsys):
    out = tmp_path / "gen"
    write_rendered(render_all(load_params(), load_config()), out)
    target = out / MODULE
    target.write_text(target.read_text().replace("w0 = (1/2)*dt", "w0 = (1/3)*dt", 1))
    assert main(["generate", "--check", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert "-    w0 = (1/3)*dt" in captured.out and "+    w0 = (1/2)*dt" in captured.out
    assert f"wmr-codegen generate --out {out}" in captured.err


def test_loaded_functions_have_the_documented_signatures_and_no_sympy():
    import subprocess
    import sys

    code = (
        "import sys; from wmr_codegen.estimator import load_functions; f = load_functions(); "
        "print(len(f.functions), 'sympy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == [str(len(SIGNATURES)), "False"]


def test_the_reader_reads_model_functions_as_executing_it_would(repo):
    """The reader is general over the emitted shapes: model_functions.py gives Model's functions."""
    functions, params = read_builder((repo / "generated" / "model_functions.py").read_text(), "model_functions.py")
    model = Model.load()
    assert params == model.params and set(functions) == set(model.functions)
    rng = np.random.default_rng(2)
    for name, f in functions.items():
        g = model.functions[name]
        args = [rng.normal(size=g.size_in(i)) for i in range(g.n_in())]
        for a, b in zip(f.call(args), g.call(args)):
            assert np.array_equal(np.asarray(a), np.asarray(b)), name


_GOOD_HEAD = "import casadi as ca\n\nPARAMS = {'r': 0.15}\n\n\ndef build() -> dict[str, ca.Function]:\n"
_GOOD_BODY = (
    "    r = 0.15\n    functions: dict[str, ca.Function] = {}\n    f_x = ca.SX.sym('x', 2)\n    x0 = f_x[0]\n"
    "    w0 = ca.sin(x0)*r**2\n    f_out = ca.reshape(ca.SX(ca.vertcat(w0, -x0)), 1, 2).T\n"
    "    functions['f'] = ca.Function('f', [f_x], [f_out], ['x'], ['f'])\n"
)


def test_the_reader_builds_a_minimal_module():
    functions, params = read_builder(_GOOD_HEAD + _GOOD_BODY + "    return functions\n", "m.py")
    assert params == {"r": 0.15}
    assert np.asarray(functions["f"]([1.0, 2.0])).ravel() == pytest.approx([np.sin(1.0) * 0.0225, -1.0])


@pytest.mark.parametrize(
    "body, reason",
    [
        ("    import os\n", "Import in build"),
        ("    w1 = __import__('os')\n", "call of '__import__'"),
        ("    w1 = ca.SX.__class__\n", "attribute"),
        ("    w1 = x0.__class__\n", "attribute"),
        ("    w1 = ca.external('f', 'lib.so')\n", "call of 'ca.external'"),
        ("    w1 = (lambda: 0)()\n", "call of"),
        ("    for i in range(3):\n        pass\n", "For in build"),
        ("    w1 = x0 if r else x0\n", "IfExp"),
        ("    w1 = open('/etc/passwd')\n", "call of 'open'"),
        ("    w1 = f_x[0:2]\n", "integer constants"),
        ("    w1 = nope + 1\n", "used before it is assigned"),
        ("    w1 = 10**10**10\n", "integer power"),
        ("    w1 = ca.sin(x=x0)\n", "keyword"),
    ],
)
def test_the_reader_refuses_anything_but_the_emitted_shapes(body, reason):
    with pytest.raises(InputError, match=reason):
        read_builder(_GOOD_HEAD + _GOOD_BODY + body + "    return functions\n", "m.py")


@pytest.mark.parametrize(
    "text, reason",
    [
        ("import os\n" + _GOOD_HEAD + _GOOD_BODY + "    return functions\n", "top-level Import"),
        (_GOOD_HEAD + _GOOD_BODY + "    return functions\nprint(1)\n", "top-level Expr"),
        (_GOOD_HEAD.replace("{'r': 0.15}", "{'r': 'x'}") + _GOOD_BODY + "    return functions\n", "dict of names to floats"),
        (_GOOD_HEAD + _GOOD_BODY, "does not end with 'return functions'"),
        ("def build(:\n", "not Python"),
    ],
)
def test_the_reader_refuses_other_modules(text, reason):
    with pytest.raises(InputError, match=reason):
        read_builder(text, "m.py")


def test_the_loader_refuses_a_directory_without_the_module_or_with_other_parameters(tmp_path, repo):
    with pytest.raises(InputError, match="no estimator_functions.py"):
        load_functions(tmp_path)
    (tmp_path / MODULE).write_text((repo / "generated" / MODULE).read_text())
    manifest = json.loads((repo / "generated" / "manifest.json").read_text())
    manifest["params"]["r"] = 0.2
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match="disagree on the parameters"):
        load_functions(tmp_path)
    with pytest.raises(InputError, match="no function ekf_model"):
        from_source(_GOOD_HEAD + _GOOD_BODY + "    return functions\n", tmp_path / MODULE)
