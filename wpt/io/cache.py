"""A small on-disk cache for derived arrays (icosphere meshes, BVHs, pixel lists):
$WPT_CACHE_DIR, else ~/.cache/wpt. Entries are .npz files named by a hash of everything they
derive from; a cache that cannot be read or written only costs a rebuild. Each kind (folder)
holds at most ``$WPT_CACHE_MAX_MB`` megabytes (default 512): storing an entry removes the
least recently used ones beyond that (a load marks an entry used), so that a sweep over many
cameras or an upgraded package (whose sources are part of some keys) cannot fill the disk.
An entry is written to a temporary file, flushed to the disk (fsync) and renamed into place; a
temporary file that a failed write leaves is removed at once, and one that a killed process left
is removed by the next prune once it is :data:`STALE_TMP_S` old (a write takes seconds).
Each entry lists its arrays' names (:data:`KEYS_ENTRY`); an entry that cannot be read (a zero-byte,
truncated or garbage file: any error while it is loaded) or whose arrays are not the ones it
lists (or the ones the caller expects) is removed and rebuilt."""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import numpy as np

from wpt.errors import WptError
from wpt.io.atomic import STALE_TMP_S, write_atomic

#: bytes each kind of entry may hold on disk; None: ``$WPT_CACHE_MAX_MB`` megabytes, default 512
MAX_BYTES: int | None = None
#: the array of an entry that lists the names of its other arrays (not returned to callers)
KEYS_ENTRY = "__wpt_keys__"


def max_bytes() -> int:
    """The byte budget of each kind (:data:`MAX_BYTES`, else ``$WPT_CACHE_MAX_MB``)."""
    if MAX_BYTES is not None:
        return MAX_BYTES
    raw = os.environ.get("WPT_CACHE_MAX_MB", "512")
    try:
        mb = float(raw)
    except ValueError:
        mb = float("nan")
    if not mb >= 0.0 or mb == float("inf"):
        raise WptError(f"WPT_CACHE_MAX_MB must be a number of megabytes >= 0, got {raw!r}")
    return int(mb * 2**20)


def cache_dir() -> Path:
    env = os.environ.get("WPT_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "wpt"


def key(*parts) -> str:
    h = hashlib.sha1()
    for p in parts:
        h.update(p.tobytes() if isinstance(p, np.ndarray) else repr(p).encode())
        h.update(b"|")
    return h.hexdigest()[:20]


def _unlink(path: Path) -> None:
    try:
        path.unlink(missing_ok=True)
    except OSError:
        pass


def _load(path: Path, keys) -> dict | None:
    """The arrays of the entry at ``path``; None if there is none, or if it is damaged (then it is
    removed): any error while it is read, no list of its arrays, other arrays than it lists, or
    (``keys`` not None) not exactly the arrays ``keys`` names."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 (zero bytes: EOFError, truncated: BadZipFile or zlib.error, garbage: ValueError...)
        _unlink(path)
        return None
    listed = arrays.pop(KEYS_ENTRY, None)
    expected = set(keys) if keys is not None else None
    if (listed is None or listed.ndim != 1 or listed.dtype.kind != "U"
            or set(listed.tolist()) != set(arrays) or (expected is not None and expected != set(arrays))):
        _unlink(path)
        return None
    return arrays


def load_or_build(kind: str, digest: str, build, keys=None):
    """The dict of arrays stored under (kind, digest), or ``build()``'s dict, stored for next time.
    ``keys`` (optional) names the arrays the entry must hold; a damaged entry (see the module's
    docstring) is removed and rebuilt."""
    limit = max_bytes()  # a bad $WPT_CACHE_MAX_MB is reported whether or not this stores
    path = cache_dir() / kind / f"{digest}.npz"
    arrays = _load(path, keys)
    if arrays is not None:
        try:
            os.utime(path)  # used now: the last to go when the kind is pruned
        except OSError:
            pass
        return arrays
    arrays = build()
    if KEYS_ENTRY in arrays:
        raise ValueError(f"{KEYS_ENTRY!r} is reserved in cache entries")
    listed = {KEYS_ENTRY: np.array(sorted(arrays), dtype=str)}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # synced before the rename (a crash leaves no empty entry); no temporary file stays
        write_atomic(path, lambda tmp: np.savez(tmp, **arrays, **listed))
        prune(path.parent, keep=path, limit=limit)
    except (OSError, WptError):
        pass  # a cache that cannot be written only costs a rebuild next time
    return arrays


def prune(folder: Path, keep: Path | None = None, limit: int | None = None) -> None:
    """Remove the least recently used entries of ``folder`` until it holds at most ``limit``
    bytes (default :func:`max_bytes`); ``keep`` (the entry just stored) stays even if it alone is
    larger. Entries another process removes meanwhile are skipped. Temporary files are not
    counted; those older than :data:`STALE_TMP_S` (a killed writer's) are removed."""
    if limit is None:
        limit = max_bytes()
    entries = []
    now = time.time()
    for p in folder.glob("*.npz"):
        try:
            st = p.stat()
        except OSError:
            continue
        if p.name.startswith("."):  # a temporary file: another process's entry being written
            if now - st.st_mtime > STALE_TMP_S:
                try:
                    p.unlink()
                except OSError:
                    pass
            continue
        entries.append((st.st_mtime, st.st_size, p))
    total = sum(e[1] for e in entries)
    for _, size, p in sorted(entries, key=lambda e: e[0]):
        if total <= limit:
            break
        if keep is not None and p == keep:
            continue
        try:
            p.unlink()
        except OSError:
            continue
        total -= size
