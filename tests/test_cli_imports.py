"""Imports (issue 13, item 6): the command line starts without the heavy libraries, and imports
run one way, down the package hierarchy and from the command line towards derive/.

The flow of the code is derive/ (SymPy) -> generated/ -> the numeric modules of wmr_codegen/ ->
wmr_codegen/cli/; a module imports what comes before it, never its own package's __init__.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "wmr_codegen"
HEAVY = ("matplotlib", "pandas", "scipy", "pyarrow", "dask", "sympy")
UNEDITABLE: set[str] = set()  # files exempt from the one-way check: none


def _heavy_after(modules: str) -> list[str]:
    """The heavy modules loaded by a fresh interpreter after `import <modules>`."""
    code = f"import {modules}, sys; print(sorted(m for m in sys.modules if m.split('.')[0] in {set(HEAVY)!r}))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    return ast.literal_eval(proc.stdout.strip())


def test_importing_the_command_line_imports_no_heavy_library():
    """`wmr-codegen --help` and the start of every command pay for none of them."""
    assert _heavy_after("wmr_codegen.cli") == []


def test_the_modules_of_a_simulate_run_import_no_heavy_library_when_imported():
    """They import them inside the functions that need them (figures, tables, sweeps)."""
    modules = ("wmr_codegen.sim.single", "wmr_codegen.sim.compiled", "wmr_codegen.sim.runner", "wmr_codegen.sim.sil",
               "wmr_codegen.sim.results", "wmr_codegen.cexport", "wmr_codegen.cbuild")
    assert _heavy_after(", ".join(modules)) == []


def _modules() -> dict[str, Path]:
    """Dotted name -> file of every module of wmr_codegen and derive (generated/ is not under them)."""
    out = {}
    for root in (PACKAGE, REPO / "derive"):
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return name in MODULES and MODULES[name].name == "__init__.py"


def _imports(name: str, path: Path) -> list[tuple[int, str, list[str]]]:
    """(line, module, names) of every import in the file, at module level or inside a function;
    names is [] for `import x`, else the names of `from x import a, b`. Relative imports resolved."""
    package = name if _is_package(name) else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")
            module = ".".join(base[: len(base) - node.level + 1] + ([node.module] if node.module else [])) if node.level else node.module
            out.append((node.lineno, module, [alias.name for alias in node.names]))
    return out


def _init_names_imported(name: str) -> list[str]:
    """The imports in module `name` of names (not submodules) of an ancestor package's __init__."""
    path = MODULES[name]
    rel = path.relative_to(REPO).as_posix()
    ancestors = {".".join(name.split(".")[:k]) for k in range(1, name.count(".") + 1)}
    bad = []
    for line, module, names in _imports(name, path):
        if module in ancestors:
            bad += [f"{rel}:{line}: import {module}"] if not names else [
                f"{rel}:{line}: from {module} import {n}" for n in names if f"{module}.{n}" not in MODULES
            ]
    return bad


def test_no_module_imports_names_of_its_own_packages_init():
    """`from wmr_codegen import __version__` (or Model) runs back up: the module then depends on
    the package's __init__, which imports the modules below it. Import from the defining module.
    A submodule (`from wmr_codegen import interrupt`) is fine."""
    bad = [b for name, path in MODULES.items() if path.relative_to(REPO).as_posix() not in UNEDITABLE
           for b in _init_names_imported(name)]
    assert not bad, bad


def test_the_exemptions_are_still_needed():
    """Each file of UNEDITABLE still has such an import; once it has none, drop it from the set."""
    names = {path.relative_to(REPO).as_posix(): name for name, path in MODULES.items()}
    assert all(rel in names and _init_names_imported(names[rel]) for rel in UNEDITABLE), UNEDITABLE


def _imported(name: str) -> set[str]:
    """Every module the file names in an import (for `from x import y`: x, and x.y if a module)."""
    out = set()
    for _, module, names in _imports(name, MODULES[name]):
        out.add(module)
        out |= {f"{module}.{n}" for n in names if f"{module}.{n}" in MODULES}
    return out


def test_imports_run_one_way():
    wrong = []
    for name in MODULES:
        imported = _imported(name)
        # derive/ is the bottom: SymPy only, nothing of the numeric package.
        if name.split(".")[0] == "derive":
            wrong += [f"{name} -> {m}" for m in imported if m.split(".")[0] == "wmr_codegen"]
        # The command line is the top: no library module imports it.
        elif not (name + ".").startswith("wmr_codegen.cli."):
            wrong += [f"{name} -> {m}" for m in imported if (m + ".").startswith("wmr_codegen.cli.")]
    # Compiling and loading C (cbuild) does not need the exporter (cexport: CasADi, the controller).
    wrong += [f"wmr_codegen.cbuild -> {m}" for m in _imported("wmr_codegen.cbuild") if m == "wmr_codegen.cexport"]
    assert not wrong, wrong
