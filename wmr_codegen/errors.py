"""The one error type for bad user input: it names the file, the key and the reason."""
from __future__ import annotations


class InputError(Exception):
    """Raised for a malformed input file; the CLI prints it on one line and exits 2."""

    def __init__(self, file: str, key: str | None, reason: str) -> None:
        self.file, self.key, self.reason = str(file), key, reason
        where = f"{self.file}: key '{key}'" if key else self.file
        super().__init__(f"{where}: {reason}")
