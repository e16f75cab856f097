"""A small on-disk cache for derived arrays (icosphere meshes, BVHs, pixel lists):
$WPT_CACHE_DIR, else ~/.cache/wpt. Entries are .npz files named by a hash of everything they
derive from; a cache that cannot be read or written only costs a rebuild. Each kind (folder)
holds at most ``$WPT_CACHE_MAX_MB`` megabytes (default 512): storing an entry removes the
least recently used ones beyond that (a load marks an entry used), so that a sweep over many
cameras or an upgraded package (whose sources are part of some keys) cannot fill the disk.
An entry is written to a temporary file and renamed into place; a temporary file that a failed
write leaves is removed at once, and one that a killed process left is removed by the next
prune once it is :data:`STALE_TMP_S` old (a write takes seconds)."""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import numpy as np

from wpt.errors import WptError

#: bytes each kind of entry may hold on disk; None: ``$WPT_CACHE_MAX_MB`` megabytes, default 512
MAX_BYTES: int | None = None
#: age in seconds past which a temporary file is taken for a killed writer's and removed
STALE_TMP_S = 3600.0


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


def load_or_build(kind: str, digest: str, build):
    """The dict of arrays stored under (kind, digest), or ``build()``'s dict, stored for next time."""
    limit = max_bytes()  # a bad $WPT_CACHE_MAX_MB is reported whether or not this stores
    path = cache_dir() / kind / f"{digest}.npz"
    try:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        try:
            os.utime(path)  # used now: the last to go when the kind is pruned
        except OSError:
            pass
        return arrays
    except (OSError, ValueError, KeyError):
        pass
    arrays = build()
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
        prune(path.parent, keep=path, limit=limit)
    except OSError:
        try:
            tmp.unlink(missing_ok=True)  # a full disk's partial file, say
        except OSError:
            pass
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
