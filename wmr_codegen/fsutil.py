"""Writing output directories whole: build in a temporary sibling, then move.

Every `--out` path is checked before anything is computed into it
(`check_output_dir`): a bad path is one InputError line, never a traceback,
and the previous contents of the directory are never lost.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from wmr_codegen.errors import InputError
from wmr_codegen.interrupt import check as check_signals
from wmr_codegen.interrupt import signals_blocked
from wmr_codegen.tomlio import read_json, read_regular_file

MANIFEST = "manifest.json"
# The manifest's "kind" says which command wrote a directory; one command never
# replaces another's output. Manifests of `generate` written before the kind
# existed have none, and count as "generate".
GENERATE_KIND = "generate"
PIL_KIND = "pil"
LEGACY_KIND = GENERATE_KIND
# mkdtemp's sibling is ".<name>.tmp-XXXXXXXX": the name may use what is left of NAME_MAX.
_TMP_EXTRA = len(".") + len(".tmp-") + 8
# A manifest is a few kB; a generated file at most a few MB (hidden = 1000 gives 1 MB of C).
MAX_MANIFEST_BYTES = 1 << 20
MAX_LISTED_BYTES = 64 << 20
# Kernel pseudo-filesystems: writes there are refused or mean something else.
_PSEUDO_ROOTS = ("/proc", "/sys", "/dev")
_PSEUDO_ALLOWED = ("/dev/shm",)


def read_manifest(directory: Path) -> Any:
    """The parsed manifest.json of `directory`, or an InputError naming it (unreadable, too
    large, not JSON, nested too deep). Every manifest wmr-codegen reads back is read here."""
    return read_json(Path(directory) / MANIFEST, MAX_MANIFEST_BYTES, "manifest")


def manifest_kind(directory: Path) -> str | None:
    """The kind of wmr-codegen output in `directory`, or None if it is not ours."""
    return _kind_and_why(directory)[0]


def _kind_and_why(directory: Path) -> tuple[str | None, str]:
    """The kind of output in `directory`, or None and why it is not ours."""
    try:
        manifest = read_manifest(directory)
    except InputError as exc:
        return None, str(exc)
    if not isinstance(manifest, dict) or manifest.get("generator") != "wmr-codegen":
        return None, f"{Path(directory) / MANIFEST}: not written by wmr-codegen"
    kind = manifest.get("kind", LEGACY_KIND)
    return (kind, "") if isinstance(kind, str) else (None, f"{Path(directory) / MANIFEST}: key 'kind' is not a string")


def read_generate_manifest(directory: Path) -> dict:
    """The manifest of a directory `wmr-codegen generate` wrote; anything else is an InputError."""
    path = Path(directory) / MANIFEST
    try:
        manifest = read_manifest(directory)
    except InputError as exc:
        raise InputError(exc.file, exc.key, f"unreadable manifest ({exc.reason})") from None
    if not (isinstance(manifest, dict) and manifest.get("generator") == "wmr-codegen"
            and manifest.get("kind", LEGACY_KIND) == GENERATE_KIND):
        raise InputError(str(path), None, "not the manifest of a directory written by 'wmr-codegen generate'")
    return manifest


def verified_file(directory: Path, manifest: dict, wanted: str) -> bytes:
    """Check the SHA-256 of every file the manifest lists and return the bytes of `wanted`.

    The bytes returned are the ones hashed, so a file cannot change between the
    check and its use. A file that is missing, not listed, or differs from its
    hash is refused with one line naming it.
    """
    directory = Path(directory)
    files = manifest.get("files")
    if not isinstance(files, dict) or wanted not in files:
        raise InputError(str(directory / MANIFEST), "files", f"does not list {wanted} with its SHA-256; regenerate the directory")
    out = b""
    for name, digest in files.items():
        parts = Path(str(name)).parts
        if not parts or Path(str(name)).is_absolute() or ".." in parts:
            raise InputError(str(directory / MANIFEST), f"files.{name}", "is not a path inside the directory")
        path = directory / name
        data = read_regular_file(path, MAX_LISTED_BYTES, "generated file")
        if hashlib.sha256(data).hexdigest() != digest:
            raise InputError(
                str(path), None,
                "differs from the SHA-256 its manifest lists (changed after 'wmr-codegen generate'); regenerate the directory",
            )
        if name == wanted:
            out = data
    return out


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if os.path.lexists(candidate):
            return candidate
    return Path(path.anchor or "/")


def _is_pseudo(path: str) -> bool:
    def under(root: str) -> bool:
        return path == root or path.startswith(root + "/")

    return any(under(r) for r in _PSEUDO_ROOTS) and not any(under(a) for a in _PSEUDO_ALLOWED)


def check_output_dir(target: Path, kind: str, in_place: bool = False) -> Path:
    """Check an output directory path and return the directory to replace.

    A symbolic link to a directory is followed: its target is replaced (the
    link itself is never renamed or removed). Raises InputError, naming the
    path, for: a dangling or looping link; a link to something that is not a
    directory; the current directory or one of its parents; a kernel
    pseudo-filesystem (/proc, /sys, /dev); a name too long for a temporary
    sibling; a parent that is a file or not writable; an existing directory
    that cannot be read, or that holds something other than a wmr-codegen
    output of this `kind` (the writing command's name: there is no "any kind",
    so one command can never replace another's output).

    in_place: the command writes into the directory itself rather than
    renaming a sibling onto it (`sweep` saves each chunk as it is done). Then
    the current directory is fine, no room is needed for a sibling's name, and
    an existing directory must itself be writable (its parent need not be).
    """
    shown = str(target)
    try:
        return _check_output_dir(Path(target), kind, shown, in_place)
    except InputError:
        raise
    except (OSError, ValueError) as exc:  # ENAMETOOLONG, ELOOP, embedded NUL, ...
        why = _why(exc) if isinstance(exc, OSError) else str(exc)
        raise InputError(shown, None, f"unusable as an output directory ({why})") from None



def check_resumable_output(out: Path, kind: str, resume: bool, held: str, digest_key: str, digest: str, differs: str) -> None:
    """--out of a command that writes in place and can --resume (sweep, tune): simulate's checks of the
    directory, then, if it holds anything, a manifest of `kind` whose `digest_key` is `digest`; `held`
    names what it holds ("a sweep"), `differs` says what differs when the digest does not match."""
    check_output_dir(out, kind, in_place=True)  # past it, a directory with anything in it holds this kind's output
    if out.is_dir() and any(out.iterdir()):
        have = read_manifest(out)  # check_output_dir read it; an InputError if it changed since
        if not isinstance(have, dict):
            raise InputError(str(out / MANIFEST), None, f"is not a wmr-codegen {kind} manifest; choose another --out")
        if not resume:
            raise InputError(str(out), None, f"holds {held} already; pass --resume to finish it, or choose another --out")
        if have.get(digest_key) != digest:
            raise InputError(str(out), None, differs)

def _check_output_dir(target: Path, kind: str, shown: str, in_place: bool) -> Path:
    if os.path.islink(target):
        link = os.readlink(target)
        try:
            real = target.resolve(strict=True)
        except (FileNotFoundError, NotADirectoryError):
            raise InputError(shown, None, f"is a dangling symbolic link (to {link}); refusing to replace it") from None
        except (RuntimeError, OSError) as exc:  # a loop: RuntimeError before Python 3.13
            raise InputError(shown, None, f"is a symbolic link that cannot be followed ({exc})") from None
        if not real.is_dir():
            raise InputError(shown, None, f"is a symbolic link to {real}, which is not a directory; refusing to replace it")
    else:
        real = Path(os.path.abspath(target))
    resolved = os.path.realpath(real)
    cwd = os.path.realpath(os.getcwd())
    if not in_place and (resolved == "/" or resolved == cwd or cwd.startswith(resolved.rstrip("/") + "/")):
        raise InputError(shown, None, "is the current directory or one of its parents; name a new subdirectory for the output")
    if _is_pseudo(resolved):
        raise InputError(shown, None, f"is on a kernel pseudo-filesystem ({resolved}); choose a directory on a real disk")
    anchor = _nearest_existing(real.parent)
    if not anchor.is_dir():
        raise InputError(shown, None, f"cannot be created: {anchor} is not a directory")
    try:
        name_max = os.pathconf(anchor, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    for part in Path(os.path.relpath(real, anchor)).parts if real != anchor else ():
        if len(os.fsencode(part)) > name_max:
            raise InputError(shown, None, f"has a name of {len(os.fsencode(part))} bytes; at most {name_max} fit")
    if not in_place and len(os.fsencode(real.name)) + _TMP_EXTRA > name_max:
        raise InputError(
            shown, None,
            f"has a name of {len(os.fsencode(real.name))} bytes; at most {name_max - _TMP_EXTRA} "
            f"leave room for the temporary sibling it is built in",
        )
    # Written into: the directory itself, if it exists and is written in place; else the parent.
    written = real if in_place and real.is_dir() else anchor
    if not os.access(written, os.W_OK | os.X_OK):
        if os.statvfs(written).f_flag & os.ST_RDONLY:  # a read-only mount: not a matter of permissions
            raise InputError(shown, None, f"cannot be written: {written} is on a read-only file system")
        raise InputError(shown, None, f"cannot be written: no write permission in {written}")
    if os.path.lexists(real):
        if not real.is_dir():
            raise InputError(shown, None, "exists and is not a directory; refusing to replace it")
        try:
            empty = not any(real.iterdir())
        except OSError as exc:
            raise InputError(shown, None, f"exists and cannot be read ({_why(exc)}); refusing to replace it") from None
        if not empty:
            have, why = _kind_and_why(real)
            if have is None:
                raise InputError(shown, None, f"exists and is not a wmr-codegen output directory ({why}); refusing to replace it")
            if have != kind:
                raise InputError(
                    shown, None,
                    f"holds a wmr-codegen '{have}' output, not a '{kind}' one; refusing to replace it (choose another directory)",
                )
            stranger = _unlisted_file(real)
            if stranger is not None:
                raise InputError(
                    shown, None,
                    f"holds {stranger}, which its manifest does not list (not written by wmr-codegen); refusing to "
                    "replace it: move that file away or choose another directory",
                )
    return real


def _our_files(directory: Path) -> list[str]:
    """Every file below directory (a symbolic link too), relative, but the manifest and __pycache__."""
    out = []
    for root, dirs, files in os.walk(directory):
        dirs[:] = [d for d in dirs if d != "__pycache__"]  # Python writes these beside __init__.py
        for d in dirs:
            if os.path.islink(os.path.join(root, d)):
                files.append(d)
        for name in files:
            rel = Path(os.path.relpath(os.path.join(root, name), directory)).as_posix()
            if rel != MANIFEST:
                out.append(rel)
    return sorted(out)


def _unlisted_file(directory: Path) -> str | None:
    """The first file that a manifest listing its files does not list; None if all are listed
    (or the manifest lists none: outputs written before the listing existed)."""
    try:
        files = read_manifest(directory).get("files")
    except (InputError, AttributeError):
        return None
    if not isinstance(files, dict):
        return None
    return next((f for f in _our_files(directory) if f not in files), None)


def _record_files(directory: Path) -> None:
    """Add the SHA-256 of every file to our manifest in `directory`, if it does not list them
    already: a later replacement then tells a file the user added from one we wrote."""
    path = directory / MANIFEST
    try:
        manifest = read_manifest(directory)
    except InputError:
        return
    if not isinstance(manifest, dict) or manifest.get("generator") != "wmr-codegen" or "files" in manifest:
        return
    manifest["files"] = {rel: _sha256(directory / rel) for rel in _our_files(directory)}
    path.write_text(json.dumps(manifest, indent=2) + "\n")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_directory_atomically(target: Path, fill: Callable[[Path], None], kind: str) -> None:
    """Call fill(tmp) on a fresh temporary directory, then move it onto `target`, which must be
    absent, empty or an output of the same `kind` (check_output_dir).

    Until the final renames nothing at `target` is touched, so an error or a
    signal while filling leaves the previous contents exactly as they were.
    The renames and the removal of the temporary directory run with SIGINT,
    SIGTERM and SIGHUP held, so no signal can interrupt them halfway.
    """
    real = check_output_dir(Path(target), kind)
    shown = str(target)
    created = missing_parents(real.parent)
    tmp: Path | None = None
    try:
        try:
            real.parent.mkdir(parents=True, exist_ok=True)
            with signals_blocked():
                tmp = Path(tempfile.mkdtemp(prefix=f".{real.name}.tmp-", dir=real.parent))
        except OSError as exc:
            raise InputError(shown, None, f"cannot be written ({_why(exc)})") from None
        fill(tmp)
        _record_files(tmp)
        os.chmod(tmp, 0o755)
        check_signals()  # a signal swallowed while filling must not let the swap happen
        with signals_blocked():
            _swap_into_place(tmp, real, shown)
        created = []
    finally:
        with signals_blocked():
            if tmp is not None and os.path.lexists(tmp):
                shutil.rmtree(tmp, ignore_errors=True)
            for d in created:  # parents made for an output that never came
                try:
                    d.rmdir()
                except OSError:
                    break


def missing_parents(parent: Path) -> list[Path]:
    """The ancestors mkdir(parents=True) would create, deepest first."""
    missing = []
    for d in (parent, *parent.parents):
        if os.path.lexists(d):
            break
        missing.append(d)
    return missing


def _swap_into_place(tmp: Path, real: Path, shown: str) -> None:
    if not os.path.lexists(real):
        try:
            tmp.rename(real)
        except OSError as exc:
            raise InputError(shown, None, f"cannot be written ({_why(exc)})") from None
        return
    old = Path(tempfile.mkdtemp(prefix=f".{real.name}.old-", dir=real.parent))
    old.rmdir()
    try:
        real.rename(old)
    except OSError as exc:
        raise InputError(shown, None, f"cannot be replaced ({_why(exc)})") from None
    try:
        tmp.rename(real)
    except BaseException as exc:
        old.rename(real)  # put the previous output back
        if isinstance(exc, OSError):
            raise InputError(shown, None, f"cannot be replaced ({_why(exc)})") from None
        raise
    try:
        shutil.rmtree(old)
    except OSError as exc:
        print(f"wmr-codegen: warning: could not remove the previous output at {old} ({_why(exc)})", file=sys.stderr)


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
