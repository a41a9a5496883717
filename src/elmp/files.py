"""File helpers at the bottom of the house: reading text and JSON with errors that name the file
and the line, and writing atomically (a temporary file in the same folder, fsync, ``os.replace``),
so that a crash never leaves a half-written file behind and a reader never sees one."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from elmp.errors import InputError


def _line_col(data: bytes, offset: int) -> tuple[int, int]:
    line = data.count(b"\n", 0, offset) + 1
    return line, offset - (data.rfind(b"\n", 0, offset) + 1) + 1


def read_text(path, kind: str = "file") -> str:
    """Read a UTF-8 text file; InputError (naming the file, and line/column) when it cannot."""
    src = str(path)
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError(f"{kind} not found", source=src) from None
    except IsADirectoryError:
        raise InputError(f"expected a {kind}, got a folder", source=src) from None
    except OSError as e:
        raise InputError(f"cannot read {kind}: {e.strerror or e}", source=src) from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line, col = _line_col(data, e.start)
        raise InputError(
            f"not UTF-8 text: byte 0x{data[e.start]:02x} at line {line}, column {col} (byte offset {e.start})",
            source=src,
        ) from None


def read_json(path, kind: str = "file"):
    """Parse a UTF-8 JSON file; InputError naming the file (and line/column) when it cannot."""
    src = str(path)
    text = read_text(path, kind)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}", source=src) from None
    except RecursionError:
        raise InputError("not valid JSON: nested too deeply", source=src) from None


def json_default(o):
    """``json.dumps(default=…)`` for numpy arrays / scalars and tuples / sets; TypeError otherwise."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, (tuple, set, frozenset)):
        return list(o)
    raise TypeError(f"object of type {type(o).__name__} is not JSON serialisable")


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write`)."""
    atomic_write(path, lambda f: f.write(text))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def _remove_stale_temporaries(folder: str, base: str) -> None:
    """Temporary files of ``base`` left by writers that were killed mid-write (their pid, in the
    name, no longer runs): removed, so that a killed and resumed run leaves no litter."""
    import glob

    for path in glob.glob(os.path.join(glob.escape(folder), f".{glob.escape(base)}.*.tmp")):
        pid = os.path.basename(path)[len(base) + 2 :].split(".")[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            with contextlib.suppress(FileNotFoundError):  # (another writer may have removed it first)
                os.unlink(path)


@contextlib.contextmanager
def atomic_h5(path):
    """``with atomic_h5(path) as f:`` fill an HDF5 file (an open ``h5py.File``) that replaces
    ``path`` only once complete and fsynced; on any failure ``path`` is untouched."""
    import uuid

    import h5py

    tmp = f"{path}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        with h5py.File(tmp, "w") as f:
            yield f
            f.flush()
            os.fsync(f.id.get_vfd_handle())
        os.replace(tmp, path)
        dfd = os.open(os.path.dirname(os.path.abspath(path)), os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def atomic_write(path, write, binary: bool = False) -> None:
    """Write a file atomically (UTF-8 text, or bytes with ``binary``): ``write(f)`` fills a
    temporary file in the target's folder, which is flushed and fsynced, given the old file's
    mode, then moved over the target with ``os.replace``; on any failure the old file is untouched
    and the temporary file removed."""
    import stat

    target = os.path.realpath(os.fspath(path))
    if os.path.exists(target) and not stat.S_ISREG(os.stat(target).st_mode):
        raise InputError(f"{path} is not a regular file (a device, FIFO or socket): write to a file", "out")
    folder = os.path.dirname(target) or "."
    os.makedirs(folder, exist_ok=True)
    try:
        mode = os.stat(target).st_mode & 0o777
    except FileNotFoundError:
        mode = 0o666 & ~_current_umask()
    base = os.path.basename(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{base}.{os.getpid()}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _remove_stale_temporaries(folder, base)
    with contextlib.suppress(OSError):  # make the rename itself durable (POSIX); best effort elsewhere
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
