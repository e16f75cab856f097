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
        # A CLI run compiles one or two modules: skipping the per-process precompiled
        # header saves about a second on a cold kernel cache (see the project's Warp notes).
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


def _source_tag() -> int:
    """A hash of the package's Python sources, as an int that kernels reference.

    Warp's module hash does not follow functions picked with ``wp.static(list[i].attr)`` (our
    NDF dispatch), so an edited NDF would otherwise load a stale cached binary. Every kernel of
    wpt references this constant, which folds the sources into the hash.
    """
    return int.from_bytes(source_digest()[:4], "little") & 0x7FFFFFFF


SOURCE_TAG = wp.constant(_source_tag())


def config_tag(*parts) -> int:
    """An int from a configuration (names, flags) for generated kernels to reference.

    Warp hashes the *source* of functions picked with ``wp.static(...)``-indexed lists, not which
    function was picked, so two kernels generated for different NDFs would share a cache entry.
    A captured int constant is hashed by value, which keeps them apart.
    """
    h = hashlib.sha1(repr(parts).encode())
    return int.from_bytes(h.digest()[:4], "little") & 0x3FFFFFFF


def module_source(obj) -> str:
    """The source text of the module that defines ``obj`` (a function or class), for
    :func:`config_tag`: code generated from modules outside the package (a material kind added
    by a user or a test) is not covered by :data:`SOURCE_TAG`."""
    import inspect
    import sys

    return inspect.getsource(sys.modules[obj.__module__])
