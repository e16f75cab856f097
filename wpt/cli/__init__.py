"""The ``wpt`` command line (also ``python -m wpt``): one module per subcommand.

Everything is validated before anything is rendered or written; a bad value gives one line
``wpt: error: <message>`` on stderr and exit status 2. Warp and the renderer are imported only
when a render actually starts, so ``wpt --help`` and validation errors are fast.
"""

from __future__ import annotations

import argparse
import atexit
import errno
import importlib
import io
import os
import sys
from collections.abc import Sequence

from wpt import __version__
from wpt.cli.flags import (  # noqa: F401
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    MASKING_NAMES_HELP,
    MATERIAL_NAMES_HELP,
    NDF_NAMES_HELP,
    SAMPLER_NAMES_HELP,
    _Formatter,
    check_device,
    check_out_dir,
    init_warp_quietly,
    parse_list,
    parse_ndfs,
    parse_resolution,
)
from wpt.errors import WptError

#: The subcommands, in the order of ``wpt --help``: each module defines
#: ``add_parser(subparsers, formatter_class)`` (its sub-parser with a one-line help) and
#: ``run(args) -> int``. They must be cheap to import (no Warp at import time): ``wpt --help``
#: imports all of them.
COMMANDS: tuple[str, ...] = ("render", "compare", "curves", "albedo", "heightfield", "converge", "stability")


def _command_modules():
    return [importlib.import_module(f"wpt.cli.{name}") for name in COMMANDS]


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors (a bad type, an unknown flag) are the one line
    ``wpt: error: ...`` and exit status 2, like every other user error; sub-parsers inherit it."""

    def error(self, message):
        command = self.prog.removeprefix("wpt").strip()
        hint = f" (see 'wpt {command} --help')" if command else " (see 'wpt --help')"
        self.exit(EXIT_USAGE, f"wpt: error: {' '.join(message.split())}{hint}\n")


class _ForgivingStdout(io.TextIOBase):
    """Standard output that a closed pipe (``wpt render ... | head -n 1``) or a full device
    (``> /dev/full``) cannot stop: the work goes on and its files are written; the first failure
    is kept (and later output dropped) for :func:`main` to report."""

    def __init__(self, stream):
        self.stream, self.failure = stream, None

    def _guard(self, call, *args):
        if self.failure is None:
            try:
                return call(*args)
            except OSError as exc:  # BrokenPipeError included
                self.failure = exc
        return None

    def write(self, text):
        self._guard(self.stream.write, text)
        return len(text)

    def flush(self):
        self._guard(self.stream.flush)

    def isatty(self):
        return bool(self._guard(self.stream.isatty))


def _stdout_status(out: _ForgivingStdout, code: int) -> int:
    """``code``, unless standard output failed: a closed pipe ends quietly (as Unix tools do), any
    other failure is one line on stderr and exit status 2."""
    out.flush()
    exc = out.failure
    if exc is None or exc.errno == errno.EPIPE:
        return code
    print(f"wpt: error: standard output: cannot write ({exc.strerror or exc})", file=sys.stderr)
    return code or EXIT_USAGE


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="wpt",
        description="A microfacet path tracer written with NVIDIA Warp kernels.",
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action="version", version=f"wpt {__version__}",
                        help="Print the version and exit.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for mod in _command_modules():
        mod.add_parser(sub, _Formatter)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``wpt`` command line; the exit status. Standard output's failures (see
    :class:`_ForgivingStdout`) neither stop the command nor raise."""
    real_stdout = sys.stdout
    sys.stdout = out = _ForgivingStdout(real_stdout)
    try:
        return _stdout_status(out, _main(argv))
    finally:
        sys.stdout = real_stdout


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version and argparse usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)
    try:
        args.argv = argv
        for mod in _command_modules():
            if args.command == mod.__name__.rsplit(".", 1)[1]:
                return mod.run(args)
        parser.error(f"unknown command {args.command!r}")
    except WptError as exc:
        message = " ".join(str(exc).split("\n"))
        print(f"wpt: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("wpt: interrupted; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def entry() -> None:
    """The ``wpt`` console script and ``python -m wpt``: :func:`main`, then a quick exit.

    Once a command has returned, its files are written and closed; what is left of a normal
    exit is the interpreter's teardown of every module and object and the native libraries'
    destructors (Warp's LLVM among them), about 0.3 s of a 1.5 s render of a tiny image. So
    the atexit handlers run, the standard streams are flushed, and the process ends with
    main's status (``os._exit``). An exception escaping main still exits the normal way."""
    code = main()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError, OSError):
            pass
    os._exit(int(code))


if __name__ == "__main__":
    entry()
