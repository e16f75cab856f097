"""Atomic file writes: a temporary file in the destination folder, checked, synced and renamed.

A file appears under its final name only when it is complete: the writer fills a hidden
temporary file next to it, the temporary file is verified (some writers, OpenImageIO's among
them, do not report a failed write on a full disk), flushed to the disk with ``fsync`` and moved
into place with ``os.replace``. On any failure (Ctrl-C included) the temporary file is removed
and the error is one line naming the file; a full disk says "No space left on device". A
temporary file that a killed process left behind is removed by the next write to that folder
once it is :data:`STALE_TMP_S` old. Importing it imports neither Warp nor numpy.
"""

from __future__ import annotations

import errno
import os
import re
import secrets
import shutil
import time
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

from wpt.errors import WptError

#: Age in seconds past which a temporary file is taken for a killed writer's and removed.
STALE_TMP_S = 3600.0
#: Names of the temporary files this module writes: ``.<stem>.<pid>-<8 hex>.tmp<suffix>``.
_TEMP_NAME = re.compile(r"^\..+\.\d+-[0-9a-f]{8}\.tmp(\.[A-Za-z0-9]+)?$")
#: Free bytes below which a failed write is reported as a full disk.
_FULL_BYTES = 1 << 20
#: The (temporary, final) paths of the writes of an open :func:`together` block.
_staged: ContextVar[list | None] = ContextVar("wpt_staged_writes", default=None)


def temp_path(path: Path) -> Path:
    """A unique hidden name in the same folder (so ``os.replace`` is atomic) that keeps the
    extension (OpenImageIO picks the format from it)."""
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    return path.with_name(f".{path.stem}.{tag}.tmp{path.suffix}")


def fsync_path(path: Path) -> None:
    """Flush a written file's data to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _disk_full(folder: Path) -> bool:
    try:
        return shutil.disk_usage(folder).free < _FULL_BYTES
    except OSError:
        return False


def _failure(path: Path, folder: Path, exc: BaseException | None) -> WptError:
    if isinstance(exc, OSError) and exc.errno == errno.ENOSPC or _disk_full(folder):
        return WptError(f"{path}: cannot write ({os.strerror(errno.ENOSPC)})")
    if isinstance(exc, OSError):
        return WptError(f"{path}: cannot write ({exc.strerror or exc})")
    return WptError(f"{path}: cannot write (the written file is incomplete)")


def write_atomic(path: str | os.PathLike, writer, verify=None) -> None:
    """Write ``path`` through ``writer(tmp)``; ``verify(tmp)`` (if given) returns whether the
    temporary file holds what was meant. Then fsync and rename into place. An OSError, a failed
    verification or a full disk becomes a one-line WptError; the temporary file never stays."""
    path = Path(path)
    tmp = temp_path(path)
    staged = _staged.get()
    try:
        writer(tmp)
        if verify is not None and not verify(tmp):
            raise _failure(path, path.parent, None)
        fsync_path(tmp)
        if staged is not None:
            staged.append((tmp, path))  # renamed, or removed, when the block ends
            return
        os.replace(tmp, path)
    except OSError as exc:
        raise _failure(path, path.parent, exc) from None
    finally:
        if staged is None or (tmp, path) not in staged:
            _remove(tmp)  # on success tmp no longer exists; on any error remove it


def _remove(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


@contextmanager
def together():
    """The files written (with :func:`write_atomic`) inside the block appear together: each is
    written and verified as usual, and all are renamed into place when the block ends without an
    error. If any write fails (or Ctrl-C comes) none of them appears."""
    staged: list = []
    token = _staged.set(staged)
    try:
        yield
        _staged.reset(token)
        token = None
        while staged:
            tmp, path = staged[0]
            try:
                os.replace(tmp, path)
            except OSError as exc:
                raise _failure(path, path.parent, exc) from None
            staged.pop(0)
    finally:
        if token is not None:
            _staged.reset(token)
        for tmp, _ in staged:
            _remove(tmp)


def remove_stale_temporaries(folder: Path, now: float | None = None) -> None:
    """Remove the temporary files (this module's, and the output-folder probes) in ``folder``
    that are older than :data:`STALE_TMP_S`: a killed process's leftovers."""
    now = time.time() if now is None else now
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for e in entries:
        if not (_TEMP_NAME.match(e.name) or e.name.startswith(".wpt-probe-")):
            continue
        try:
            if e.is_file(follow_symlinks=False) and now - e.stat(follow_symlinks=False).st_mtime > STALE_TMP_S:
                os.unlink(e.path)
        except OSError:
            pass
