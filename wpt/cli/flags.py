"""What the subcommands share: the help formatter, value parsing, the output-folder and device
checks, and Warp's quiet start. Cheap to import (no Warp, no numpy): ``wpt --help`` imports it."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from wpt import names
from wpt.errors import WptError

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

# The names shown in --help, from the registry.
NDF_NAMES_HELP = ", ".join(names.NDFS)
SAMPLER_NAMES_HELP = ", ".join(names.SAMPLERS)
MASKING_NAMES_HELP = ", ".join(names.MASKINGS)
MATERIAL_NAMES_HELP = ", ".join((*names.CONDUCTORS, "plastic"))
MULTISCATTER_NAMES_HELP = ", ".join(names.MULTISCATTER)


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)``; flags whose real default depends on other flags (stored as None
    so that explicit values can override a scene file) carry the text in ``shown_default``."""

    def _get_help_string(self, action):
        shown = getattr(action, "shown_default", None)
        if shown is not None:
            return f"{action.help} (default: {shown})"
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def _add(parser, *names, shown_default: str | None = None, **kw):
    action = parser.add_argument(*names, **kw)
    action.shown_default = shown_default
    return action


def parse_resolution(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    try:
        if len(parts) != 2:
            raise ValueError
        w, h = int(parts[0]), int(parts[1])
    except ValueError:
        raise WptError(f"resolution {text!r} is not WxH (e.g. 96x64)") from None
    if w <= 0 or h <= 0 or w > 65536 or h > 65536:
        raise WptError(f"resolution {text!r} must be between 1x1 and 65536x65536")
    return w, h


def parse_list(text: str, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",")]
    if not text.strip() or any(not t for t in items):
        raise WptError(f"{what} {text!r}: empty name in list")
    out: list[str] = []
    for t in items:
        if t not in out:
            out.append(t)
    return out


def parse_ndfs(text: str) -> list[str]:
    """``NAME[,NAME...]`` of NDFs, or ``all``."""
    return parse_choices(text, "NDF", names.NDFS)


def parse_choices(text: str, what: str, allowed) -> list[str]:
    """``NAME[,NAME...]`` of names in ``allowed`` (the one message for an unknown ``what``), or
    ``all`` (every one, in ``allowed``'s order)."""
    if text.strip() == "all":
        return list(allowed)
    chosen = parse_list(text, what)
    for n in chosen:
        names.check(what, n, allowed)
    return chosen


def parse_multiscatter(text: str) -> list[str]:
    """``MODE[,MODE...]`` or ``all`` (every mode, in :data:`wpt.names.MULTISCATTER` order)."""
    return parse_choices(text, "multiscatter mode", names.MULTISCATTER)


def check_out_dir(out: Path) -> None:
    """Create ``out``, prove it is writable by writing and deleting a probe file (removed in
    every case, a full disk's included), and remove the temporary files a killed run left there
    (:func:`wpt.io.atomic.remove_stale_temporaries`)."""
    from wpt.io.atomic import remove_stale_temporaries

    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise WptError(f"output folder '{out}' exists and is not a folder") from None
    except OSError as exc:
        raise WptError(f"cannot create output folder '{out}' ({exc.strerror or exc})") from None
    if not out.is_dir():
        raise WptError(f"output folder '{out}' exists and is not a folder")
    probe = out / f".wpt-probe-{os.getpid()}"
    try:
        with open(probe, "wb") as f:
            f.write(b"probe")
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        raise WptError(f"output folder '{out}' is not writable ({exc.strerror or exc})") from None
    finally:
        try:
            probe.unlink()
        except OSError:
            pass
    remove_stale_temporaries(out)


def check_name_lengths(out: Path, names) -> None:
    """Each output file name, and the temporary name it is first written under, fits the output
    folder's file system (checked before any work starts)."""
    from wpt.io.atomic import temp_path

    try:
        limit = os.pathconf(out, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    for name in names:
        longest = len(temp_path(out / name).name.encode())
        if longest > limit:
            raise WptError(f"output file name '{name}' is too long for '{out}' ({longest} bytes with its "
                           f"temporary prefix and suffix; the limit is {limit})")


def init_warp_quietly() -> None:
    """Initialize Warp with the process's native stderr silenced.

    On machines without a CUDA driver Warp's native code prints "Warp CUDA warning: Could not
    find or load the NVIDIA CUDA driver ..." whatever the log level; the CLI reports devices
    itself (``--device cuda`` without a GPU is a one-line error), so the line is only noise.
    """
    from wpt import _warp

    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable fd 2: nothing to silence
        _warp.init()
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            _warp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def check_device(device: str) -> None:
    """The renderer's device check (:func:`wpt.render.renderer.check_device`), with Warp started
    quietly first where the check needs it (CUDA)."""
    if device == "cuda":
        init_warp_quietly()
        from wpt.render.renderer import check_device as renderer_check_device

        renderer_check_device(device)
