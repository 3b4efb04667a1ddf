"""Writing output directories whole: build in a temporary sibling, then move."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from wmr_codegen.errors import InputError

MANIFEST = "manifest.json"


def is_ours(directory: Path) -> bool:
    """A directory wmr-codegen may replace: absent, empty, or holding our manifest."""
    if not directory.exists():
        return True
    if not directory.is_dir():
        return False
    if not any(directory.iterdir()):
        return True
    try:
        manifest = json.loads((directory / MANIFEST).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(manifest, dict) and manifest.get("generator") == "wmr-codegen"


def write_directory_atomically(target: Path, fill: Callable[[Path], None]) -> None:
    """Call fill(tmp) on a fresh temporary directory, then move it onto `target`.

    Until the final renames nothing at `target` is touched, so an error while
    filling leaves the previous contents exactly as they were.
    """
    target = Path(target)
    if not is_ours(target):
        raise InputError(str(target), None, "exists and is not a wmr-codegen output directory; refusing to replace it")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        fill(tmp)
        os.chmod(tmp, 0o755)
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            old.rmdir()
            target.rename(old)
            tmp.rename(target)
            shutil.rmtree(old)
        else:
            tmp.rename(target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def write_file_atomically(path: Path, data: bytes | str) -> None:
    """Write one file through a temporary sibling and os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
