"""Layout (issue 13, item 6): no source file over MAX_LINES lines, so that each stays one room a
newcomer can read. generated/ (written by `wmr-codegen generate`) is not under the folders checked."""
from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FOLDERS = ("wmr_codegen", "derive", "tests")
MAX_LINES = 400
ALLOWED: set[str] = set()  # files that may be longer: none


def _line_counts() -> dict[str, int]:
    return {
        path.relative_to(REPO).as_posix(): len(path.read_text(encoding="utf-8").splitlines())
        for folder in FOLDERS for path in sorted((REPO / folder).rglob("*.py"))
    }


def test_no_source_file_is_over_the_limit():
    long = {rel: n for rel, n in _line_counts().items() if n > MAX_LINES and rel not in ALLOWED}
    assert not long, f"over {MAX_LINES} lines (split by theme): {long}"


def test_the_allowed_files_exist():
    assert ALLOWED <= set(_line_counts()), ALLOWED - set(_line_counts())
