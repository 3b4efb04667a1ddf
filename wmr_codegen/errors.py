"""The one error type for bad user input: it names the file, the key and the reason."""
from __future__ import annotations

# The CLI promises one readable line. A reason that quotes the user's value (a
# 20 000-element array, a megabyte string) is cut; the file and the key are cut
# only when they alone are absurdly long. Limits are in docs/DECISIONS.md.
MAX_FILE_CHARS = 240
MAX_KEY_CHARS = 120
MAX_REASON_CHARS = 300


def one_line(text: str) -> str:
    """Escape every non-printable character, so a message stays on one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def cut(text: str, limit: int, keep_end: bool = False) -> str:
    """At most `limit` characters; the cut is marked with an ellipsis and the full length."""
    if len(text) <= limit:
        return text
    mark = f"... [{len(text)} chars]"
    room = max(limit - len(mark), 1)
    return mark + text[-room:] if keep_end else text[:room] + mark


class InputError(Exception):
    """Raised for a malformed input file; the CLI prints it on one line and exits 2."""

    def __init__(self, file: str, key: str | None, reason: str) -> None:
        self.file, self.key, self.reason = str(file), key, reason
        # The tail of a path names the file; the head of a key or reason is what matters.
        shown_file = cut(one_line(self.file), MAX_FILE_CHARS, keep_end=True)
        where = f"{shown_file}: key '{cut(one_line(key), MAX_KEY_CHARS)}'" if key else shown_file
        super().__init__(f"{where}: {cut(one_line(str(reason)), MAX_REASON_CHARS)}")
