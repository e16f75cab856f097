"""One place that imports and configures Warp for the whole package."""

import hashlib
import os
import pathlib
import threading

import warp as wp

_lock = threading.Lock()
_ready = False


def init() -> None:
    """Configure Warp once: quiet logging, no precompiled header for few-module CLI runs."""
    global _ready
    with _lock:
        if _ready:
            return
        wp.config.log_level = wp.LOG_ERROR
        # A CLI run compiles one or two modules, too few to repay building the per-process
        # precompiled header on a cold kernel cache (see the project's Warp notes).
        wp.config.use_precompiled_headers = os.environ.get("WPT_WARP_PCH", "0") == "1"
        wp.init()
        _ready = True


_digest = None


def source_digest() -> bytes:
    """SHA-1 of the package's Python sources (computed once per process)."""
    global _digest
    if _digest is None:
        h = hashlib.sha1()
        for p in sorted(pathlib.Path(__file__).parent.rglob("*.py")):
            h.update(p.read_bytes())
        _digest = h.digest()
    return _digest


def config_tag(*parts) -> int:
    """The one workaround for Warp's kernel-cache hash: an int that a generated kernel compares
    against (in a branch that is never taken), so that Warp hashes it by value.

    Warp's module hash covers the *source text* of the functions a kernel calls, but not which
    function a ``wp.static(...)`` expression picks from a Python list (our NDF and material-kind
    dispatch) nor the code of the functions so picked. Without this, an edited NDF module would
    load a stale cached binary, and two kernels generated for different NDFs or kinds would share
    one cache entry. The tag folds in the package's sources (:func:`source_digest`) and the
    configuration ``parts`` (names, flags, the source of modules outside the package).
    """
    h = hashlib.sha1(source_digest())
    h.update(repr(parts).encode())
    return int.from_bytes(h.digest()[:4], "little") & 0x3FFFFFFF


#: :func:`config_tag` of the package's sources alone, for the module-level kernels.
SOURCE_TAG = wp.constant(config_tag("sources"))


def module_source(obj) -> str:
    """The source text of the module that defines ``obj`` (a function or class), for
    :func:`config_tag`: code generated from modules outside the package (a material kind added
    by a user or a test) is not covered by :data:`SOURCE_TAG`."""
    import inspect
    import sys

    return inspect.getsource(sys.modules[obj.__module__])
