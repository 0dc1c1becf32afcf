"""Atomic file output: a file is either its old content or the complete new one, never partial.

At the bottom of the layers (it imports nothing from coopmanip), so that every writer uses it:
the synthesis cache, the campaign runner and report, the run directories, figures and animations.

**One writer per output.** :func:`claimed` holds an advisory lock on an output path (``.NAME.lock``
beside it, ``fcntl.flock``: released by the system when the process ends, however it ends) for as long as
a command writes there; a second process asking for the same path gets :class:`Busy`. Holding the lock,
it removes what a killed writer left beside the path (hidden ``.NAME.*.tmp`` and ``.NAME.*.old``
folders and files, and ``.NAME.lock`` files no process holds: no live writer can own them), and on failure
the parent folders it had to create.
Where ``fcntl`` is missing (Windows) there is no lock, and stale temporaries are left alone.

**Which folders are coopmanip's.** Every output folder coopmanip writes whole (a run directory, a
reproduction and each run directory in it) holds a record of its files, :data:`OUTPUT_RECORD`
(:func:`record_output`): the format :data:`OUTPUT_RECORD_FORMAT` and the SHA-256 digest of every file
under the folder, written last, when the folder is complete. :func:`foreign_entry` compares a folder with
its record; a folder it finds anything foreign in (no record, a file the record does not list or whose
content changed since, a link, a special file) is not coopmanip's to delete, whatever else it holds.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import secrets
import shutil
import signal
import sys
import threading
from pathlib import Path
from typing import Iterator

try:
    import fcntl
except ImportError:  # pragma: no cover  (Windows)
    fcntl = None

__all__ = ["atomic_file", "write_bytes_atomic", "Terminated", "sigterm_unwinds", "terminated", "check_terminated",
           "Busy", "claimed", "remove_stale_files", "sibling_name", "scratch_folder",
           "plain_name", "PLAIN_NAME", "OUTPUT_RECORD", "OUTPUT_RECORD_FORMAT", "record_output", "add_to_record",
           "foreign_entry", "default_cache_dir"]

#: A name that may become a file or folder name: letters, digits, ``_ . + -`` and inner spaces, at most 100
#: characters, not starting with a dot or a space (no separators, no ``..``, nothing hidden).
PLAIN_NAME = re.compile(r"[^\W][\w.+ -]{0,99}")


def default_cache_dir() -> Path:
    """The cache folder of the synthesis and of the task-path check: ``$COOPMANIP_CACHE``, else
    ``~/.cache/coopmanip`` (here, not in :mod:`coopmanip.synthesis.cache`, so that a run without a quasi-LPV
    design finds it without loading the LPV synthesis)."""
    env = os.environ.get("COOPMANIP_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "coopmanip"


def plain_name(name: str) -> bool:
    """Whether ``name`` is a :data:`PLAIN_NAME` (it cannot steer a path out of its folder)."""
    return isinstance(name, str) and PLAIN_NAME.fullmatch(name) is not None and not name.endswith(" ")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread by :func:`sigterm_unwinds`: the stack unwinds as for Ctrl-C, so every
    writer removes its temporaries (and a campaign keeps its finished chunks)."""


_terminated = threading.Event()
_unwinding = threading.Event()  # sigterm_unwinds is active


def _raise_terminated(signum, frame):
    _terminated.set()
    raise Terminated()


def terminated() -> bool:
    """Whether SIGTERM arrived during the last :func:`sigterm_unwinds` block, however the code it interrupted took
    the exception (an import it interrupts fails with ``ImportError: initialization failed``, for one)."""
    return _terminated.is_set()


def check_terminated() -> None:
    """Within :func:`sigterm_unwinds`, raise :class:`Terminated` if SIGTERM arrived: for a handler that would take
    its exception for an ordinary failure (a figure skipped, say) and carry on. Elsewhere nothing."""
    if _unwinding.is_set() and _terminated.is_set():
        raise Terminated()


@contextlib.contextmanager
def sigterm_unwinds() -> Iterator[None]:
    """While the block runs in the main thread, SIGTERM raises :class:`Terminated` (else: nothing changes). One
    that the code it interrupted swallowed is raised again by :func:`check_terminated`: before a writer commits
    (:func:`atomic_file`), and when the block ends; one raised where Python cannot propagate it (a weakref
    callback, a finaliser) is not printed as an ignored exception."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    outermost = previous is not _raise_terminated
    if outermost:
        _terminated.clear()
        _unwinding.set()
    hook = sys.unraisablehook

    def quiet(unraisable):
        if not isinstance(unraisable.exc_value, Terminated):
            hook(unraisable)

    sys.unraisablehook = quiet
    try:
        yield
        check_terminated()
    finally:
        signal.signal(signal.SIGTERM, previous)
        sys.unraisablehook = hook
        if outermost:
            _unwinding.clear()


class Busy(RuntimeError):
    """Another process is writing the path (it holds its lock); ``pid`` is that process's id, if known."""

    def __init__(self, path: Path, pid: int | None):
        self.path, self.pid = path, pid
        who = f"another process (pid {pid})" if pid else "another process"
        super().__init__(f"{path}: {who} is writing it; wait for it to finish, or choose another output")


_held: dict[Path, int] = {}
_held_guard = threading.Lock()


def _lock_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.lock")


def _make_parents(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing ancestors; the ones created, deepest first."""
    missing = []
    while not folder.exists():
        missing.append(folder)
        if folder.parent == folder:
            break
        folder = folder.parent
    for f in reversed(missing):
        f.mkdir(exist_ok=True)
    return missing


#: The hidden folders beside an output folder NAME while it is written or replaced: ``.NAME.HEX.tmp``,
#: ``.NAME.HEX.old`` (HEX: 12 hexadecimal digits, :func:`sibling_name`).
_TEMPORARY_FOLDER = re.compile(r"\.(?P<name>.+)\.[0-9a-f]{12}\.(tmp|old)")
#: The lock file of an output NAME (:func:`claimed`): ``.NAME.lock``, holding its writer's pid (or nothing yet).
_LOCK_FILE = re.compile(r"\.(?P<name>.+)\.lock")
#: The hidden file of :func:`atomic_file` while it writes ``STEM.SUFFIX``: ``.STEM.HEX.tmp.SUFFIX`` (8 digits).
_TEMPORARY_FILE = re.compile(r"\..+\.[0-9a-f]{8}\.tmp(\.[^.]*)?")


def sibling_name(path: Path, kind: str) -> Path:
    """A fresh hidden name beside the folder ``path``: ``.NAME.HEX.tmp`` (``kind="tmp"``) or ``.NAME.HEX.old``."""
    return path.with_name(f".{path.name}.{secrets.token_hex(6)}.{kind}")


@contextlib.contextmanager
def scratch_folder(path: Path) -> Iterator[Path]:
    """A fresh hidden folder beside the output folder ``path`` (:func:`sibling_name`, so that a killed
    writer's is removed as its other temporaries are), for files to be moved into the output; removed on exit."""
    folder = sibling_name(Path(path), "tmp")
    folder.mkdir()
    try:
        yield folder
    finally:
        _remove(folder)


def _remove(entry: Path) -> None:
    if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            entry.unlink()


def _drop_stale_lock(entry: Path) -> bool:
    """If ``entry`` is a lock file of :func:`claimed` (a pid or nothing in it), remove it when no process holds it:
    the probe takes the lock and lets it go, and whoever lets a lock go removes its file (never someone else's
    live lock). Whether it was such a lock file."""
    match = _LOCK_FILE.fullmatch(entry.name)
    if match is None or entry.is_symlink() or not entry.is_file():
        return False
    try:
        text = entry.read_bytes()[:33].strip()
    except OSError:
        return False
    if len(text) > 32 or (text and not text.isdigit()):
        return False  # not one of ours: someone else's file of that name
    _is_claimed_elsewhere(entry.parent / match["name"])
    return True


def _remove_stale(path: Path) -> None:
    """Remove the hidden temporaries that killed writers left in ``path``'s folder: ``path``'s own (the caller
    holds its lock), and any other output's whose lock no process holds, that lock file too."""
    for entry in list(path.parent.iterdir()):
        if entry.name != _lock_path(path).name and _drop_stale_lock(entry):
            continue
        match = _TEMPORARY_FOLDER.fullmatch(entry.name)
        if match is None or not entry.is_dir() or entry.is_symlink():
            continue
        owner = path.parent / match["name"]
        if owner == path or not _is_claimed_elsewhere(owner):
            if entry.name.endswith(".old") and not owner.exists():
                os.replace(entry, owner)  # killed between the two renames of a replacement: the old folder back
            else:
                _remove(entry)


def _is_claimed_elsewhere(path: Path) -> bool:
    """Whether another process (or this one) holds ``path``'s lock."""
    with _held_guard:
        if path in _held:
            return True
    try:
        fd = _acquire(path)
    except Busy:
        return True
    except OSError:
        return True  # a folder we cannot write: leave its files alone
    _release(path, fd)
    return False


def remove_stale_files(folder: Path) -> None:
    """Remove the :func:`atomic_file` temporaries in ``folder`` (the caller holds the folder: a killed writer's)."""
    if folder.is_dir():
        for entry in list(folder.iterdir()):
            if _TEMPORARY_FILE.fullmatch(entry.name) and entry.is_file():
                _remove(entry)


def _acquire(path: Path) -> int | None:
    """Lock ``path`` (the caller has created its parent); the open lock file, or :class:`Busy`."""
    if fcntl is None:
        return None
    lock = _lock_path(path)
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            try:
                pid = int(os.read(fd, 32).decode().strip() or 0) or None
            except (OSError, ValueError):
                pid = None
            os.close(fd)
            raise Busy(path, pid) from None
        try:  # the file may have been removed by its last holder between our open and our lock: retry
            same = os.path.samestat(os.fstat(fd), os.stat(lock))
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
            return fd
        os.close(fd)


def _release(path: Path, fd: int | None) -> None:
    if fd is None:
        return
    with contextlib.suppress(FileNotFoundError):
        os.unlink(_lock_path(path))
    os.close(fd)


@contextlib.contextmanager
def claimed(path: Path) -> Iterator[Path]:
    """Hold the output ``path`` for this process while the block runs (module docstring); yields it absolute.

    Creates the missing parent folders (removed again, if still empty, when the block fails), takes the
    lock (:class:`Busy` if another process holds it), removes a killed writer's temporaries, and on exit
    releases the lock and removes the lock file. Re-entrant within a process.
    """
    path = Path(os.path.abspath(Path(path).expanduser()))
    with _held_guard:
        if path in _held:
            _held[path] += 1
            nested = True
        else:
            nested = False
    if nested:
        try:
            yield path
        finally:
            with _held_guard:
                _held[path] -= 1
        return
    created = _make_parents(path.parent)
    try:
        fd = _acquire(path)
    except BaseException:
        _remove_empty(created)
        raise
    with _held_guard:
        _held[path] = 1
    try:
        if fd is not None:
            _remove_stale(path)
        yield path
    except BaseException:
        _release_all(path, fd)
        _remove_empty(created)
        raise
    _release_all(path, fd)


def _release_all(path: Path, fd: int | None) -> None:
    with _held_guard:
        _held.pop(path, None)
    _release(path, fd)


def _remove_empty(folders: list[Path]) -> None:
    for f in folders:  # deepest first
        try:
            f.rmdir()
        except OSError:
            break


@contextlib.contextmanager
def atomic_file(path: Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success move it onto ``path``.

    The temporary name keeps ``path``'s suffix (writers pick the format from it) and
    starts with a dot; it is removed if writing fails.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{secrets.token_hex(4)}.tmp{path.suffix}")
    try:
        yield tmp
        check_terminated()  # a SIGTERM swallowed while writing: the file is not committed
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (flushed to disk before the rename)."""
    with atomic_file(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())


# --- ownership of output folders ----------------------------------------------------------------

#: The record of an output folder's files (module docstring), in the folder itself.
OUTPUT_RECORD = ".coopmanip-output.json"
#: Its ``format``: no other program writes a file of that name with this value.
OUTPUT_RECORD_FORMAT = "coopmanip-output/1"


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _entries(folder: Path, only: tuple[str, ...] | None = None) -> Iterator[tuple[str, Path]]:
    """Every entry under ``folder`` but its record, as ``(path relative to folder, path)``, folders before their
    content, links not followed; with ``only``, the entries that are one of those relative paths or lie under
    one."""
    for root, dirs, files in os.walk(folder, followlinks=False):
        for name in sorted(dirs) + sorted(files):
            path = Path(root) / name
            rel = path.relative_to(folder).as_posix()
            if rel != OUTPUT_RECORD and (only is None or any(rel == o or rel.startswith(o + "/") for o in only)):
                yield rel, path


def record_output(folder: Path, *, only: tuple[str, ...] | None = None) -> Path:
    """Write ``folder``'s :data:`OUTPUT_RECORD`: the digest of every file under it (call it when the folder is
    complete, before it is moved into place), or with ``only`` of the files at or under those relative paths
    (a folder whose other content is checked otherwise: a campaign comparison's own files beside its campaigns).
    Returns the record's path."""
    folder = Path(folder)
    files = {rel: _digest(path) for rel, path in _entries(folder, only) if path.is_file() and not path.is_symlink()}
    record = folder / OUTPUT_RECORD
    record.write_text(json.dumps({"format": OUTPUT_RECORD_FORMAT, "files": files}, indent=1) + "\n",
                      encoding="utf-8")
    return record


def add_to_record(folder: Path, path: Path) -> None:
    """List ``path``, a file coopmanip has just written under ``folder``, in the folder's record, when the folder
    has coopmanip's record (a page ``coopmanip view`` adds to a run directory keeps the run
    replaceable by ``--force``); a folder without a record is left as it is. The record is rewritten atomically."""
    folder, path = Path(folder), Path(path)
    if not (folder / OUTPUT_RECORD).is_file():
        return
    try:
        rel = path.resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        return
    record = json.loads((folder / OUTPUT_RECORD).read_text(encoding="utf-8"))
    if not isinstance(record, dict) or record.get("format") != OUTPUT_RECORD_FORMAT:
        return
    record["files"] = {**record.get("files", {}), rel: _digest(path)}
    write_bytes_atomic(folder / OUTPUT_RECORD, (json.dumps(record, indent=1) + "\n").encode("utf-8"))


def foreign_entry(folder: Path, *, only: tuple[str, ...] | None = None) -> str | None:
    """What in ``folder`` coopmanip did not write, as a phrase naming it (``None``: every file under it is one
    its :data:`OUTPUT_RECORD` lists, with the content recorded). No record, or one that is not coopmanip's, makes
    the whole folder foreign. With ``only``, the entries at or under those relative paths alone are checked (none
    there: ``None``)."""
    folder = Path(folder)
    if only is not None and next(_entries(folder, only), None) is None:
        return None
    try:
        record = json.loads((folder / OUTPUT_RECORD).read_text(encoding="utf-8"))
    except FileNotFoundError:
        names = sorted(p.name for p in folder.iterdir())
        shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
        return (f"{shown} (no {OUTPUT_RECORD}, the record of its files coopmanip writes into every output folder, "
                "so none of them is known to be coopmanip's)")
    except (OSError, UnicodeDecodeError, ValueError):
        return f"{OUTPUT_RECORD} is not coopmanip's record of its files"
    files = record.get("files") if isinstance(record, dict) else None
    if not isinstance(files, dict) or record.get("format") != OUTPUT_RECORD_FORMAT:
        return f"{OUTPUT_RECORD} is not coopmanip's record of its files"
    for rel, path in _entries(folder, only):
        if path.is_symlink():
            return f"{rel} (a link, which coopmanip never writes)"
        if path.is_dir():
            continue
        if not path.is_file():
            return f"{rel} (not a plain file)"
        if rel not in files:
            return f"{rel} (coopmanip did not write it)"
        try:
            same = _digest(path) == files[rel]
        except OSError:
            return f"{rel} (unreadable)"
        if not same:
            return f"{rel} (changed since coopmanip wrote it)"
    return None
