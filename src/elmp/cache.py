"""The on-disk cache of derived robot data: parsed URDFs, fitted spheres, convex hulls and
self-collision pairs, observation banks. Everything in it is a deterministic function of its
key (the content of the source files and the parameters), so a stale entry cannot be read, and
deleting the folder only costs the time to rebuild.

The folder is ``$ELMP_CACHE``, default ``~/.cache/elmp``. The package ships the entries of the
default Panda (``elmp/derived/``, ~0.2 MB: hulls, fitted spheres, self-collision pairs): an entry
missing from the folder is read from there when the package has one of that very key, so a fresh
install does not spend its first run fitting spheres (``python -m elmp.robot.shipped`` rewrites
them after a change that alters their keys). Entries are JSON or ``.npz`` (never
pickles: a cache folder may be shared), written atomically (temporary file + ``os.replace``), so
two processes building the same entry at once both end with a complete one.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile

import numpy as np

#: the entries shipped with the package (same names as in the cache folder)
PACKAGED = os.path.join(os.path.dirname(os.path.abspath(__file__)), "derived")
#: the shipped entries' name patterns (the parsed URDF is keyed by its install path: not shipped)
PACKAGED_PATTERNS = ("hulls-panda-*.npz", "spheres-panda-*.json", "self-pairs-panda-*.json", "surface-panda-*.npz")


def _root() -> str:
    return os.environ.get("ELMP_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "elmp")


def _packaged(path: str) -> str | None:
    """The shipped copy of the cache entry ``path``, if the package has that very entry."""
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(_root()))
    if rel.startswith(".."):
        return None
    p = os.path.join(PACKAGED, rel)
    return p if os.path.isfile(p) else None


def cache_dir(sub: str | None = None) -> str:
    """The cache folder (or its subfolder ``sub``), created if needed."""
    d = _root()
    if sub:
        d = os.path.join(d, sub)
    os.makedirs(d, exist_ok=True)
    return d


def digest(*parts, n: int = 20) -> str:
    """A hex key of ``parts``: bytes and arrays by content, anything else as sorted JSON."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, bytes):
            h.update(p)
        elif isinstance(p, np.ndarray):
            h.update(str((p.dtype, p.shape)).encode())
            h.update(np.ascontiguousarray(p).tobytes())
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
        h.update(b"\x00")
    return h.hexdigest()[:n]


def _tmp(path: str) -> str:
    return f"{path}.{os.getpid()}.{os.urandom(4).hex()}.tmp"


def load_json(path: str):
    """The JSON entry at ``path`` (or its shipped copy), or None when it is missing or
    unreadable (then rebuilt)."""
    for p in (path, _packaged(path)):
        if p is None:
            continue
        try:
            with open(p, encoding="utf-8") as f:
                return json.load(f)
        except (OSError, ValueError):
            continue
    return None


def save_json(path: str, obj) -> None:
    tmp = _tmp(path)
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(obj, f)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def load_npz(path: str) -> dict[str, np.ndarray] | None:
    """The arrays of the ``.npz`` entry at ``path`` (or its shipped copy), or None when missing
    or unreadable."""
    for p in (path, _packaged(path)):
        if p is None:
            continue
        try:
            with np.load(p, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
            continue
    return None


def save_npz(path: str, arrays: dict[str, np.ndarray]) -> None:
    tmp = _tmp(path) + ".npz"
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
