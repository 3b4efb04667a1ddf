"""Packaging: `pip install .` (not editable, as CI and a user install it) ships every subpackage and
every data file. pyproject lists packages by name, so a new subpackage left out of the list imports in
an editable checkout and fails only after a real install."""
from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SETUPTOOLS = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]


def _source_packages() -> set[str]:
    found = set()
    for root in ("derive", "wmr_codegen"):
        for init in (REPO / root).rglob("__init__.py"):
            found.add(".".join(init.parent.relative_to(REPO).parts))
    return found


def test_every_subpackage_with_an_init_is_listed():
    missing = _source_packages() - set(SETUPTOOLS["packages"])
    assert not missing, f"add to [tool.setuptools] packages in pyproject.toml: {sorted(missing)}"


def test_every_data_and_template_file_matches_a_package_data_pattern():
    patterns = SETUPTOOLS["package-data"]["wmr_codegen"]
    base = REPO / "wmr_codegen"
    shipped = {p for pat in patterns for p in base.glob(pat)}  # setuptools' glob: '*' stops at '/'
    unshipped = [
        p.relative_to(base).as_posix()
        for folder in ("data", "templates") for p in (base / folder).rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p not in shipped
    ]
    assert not unshipped, f"add to package-data in pyproject.toml: {unshipped}"
