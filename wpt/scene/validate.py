"""Checks of the values a user gives (names, roughness lists, spp, seed, depths, numbers sent to
the renderer as float32, the files named), each with the one message for its kind of bad input;
Warp-free."""

from __future__ import annotations

import errno
import math
import os
import stat
from collections.abc import Sequence

from wpt import limits, names
from wpt.errors import WptError, unknown_choice
from wpt.scene.spec import (
    CONDUCTORS,
)

#: Material names accepted by ``--material`` / ``[ladder] material``.
LADDER_MATERIALS = (*CONDUCTORS, "plastic")
#: Row kinds accepted by ``--rows`` / ``[ladder] rows``.
ROW_KINDS = ("metal", "plastic")
#: Default roughness values of the ladder (0.1, 0.2, ..., 0.9).
DEFAULT_ROUGHNESS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)

MAX_SEED = 2**31 - 1
#: The largest finite float32: every float the renderer receives is float32.
FLOAT32_MAX = 3.4028234663852886e38


# --------------------------------------------------------------------------------------------
# Names (wpt.names: no Warp)
# --------------------------------------------------------------------------------------------


def ndf_names() -> tuple[str, ...]:
    return tuple(names.NDFS)


def masking_names() -> tuple[str, ...]:
    return tuple(names.MASKINGS)


def check_ndf(name: str) -> str:
    return names.check("NDF", name, names.NDFS)


def check_masking(name: str) -> str:
    return names.check("masking", name, names.MASKINGS)


def resolve_sampler(ndf_name: str, sampler: str | None) -> str:
    """The sampler to use for ``ndf_name``: ``sampler`` if that NDF supports it, its default if
    ``sampler`` is None; otherwise the one error for a sampler the NDF does not have."""
    return names.check_sampler(check_ndf(ndf_name), sampler)


def check_ladder_material(name: str) -> str:
    if name not in LADDER_MATERIALS:
        raise unknown_choice("material", name, LADDER_MATERIALS)
    return name


def check_rows(rows: Sequence[str]) -> tuple[str, ...]:
    rows = tuple(rows)
    if not rows:
        raise WptError("rows must name at least one row (choose from: metal, plastic)")
    limits.check_cap("number of rows", len(rows), limits.MAX_ROWS)
    for r in rows:
        if r not in ROW_KINDS:
            raise unknown_choice("row", r, ROW_KINDS)
    return rows


def check_rung_count(n: int) -> int:
    """``n`` if a ladder may have that many roughness values (:data:`wpt.limits.MAX_RUNGS`)."""
    return limits.check_cap("number of roughness values", n, limits.MAX_RUNGS)


def check_roughness(values: Sequence[float]) -> tuple[float, ...]:
    if not hasattr(values, "__len__"):  # an iterator: it cannot be counted before it is read
        values = tuple(values)
    check_rung_count(len(values))
    values = tuple(float(v) for v in values)
    if not values:
        raise WptError("roughness: at least one value is needed")
    for v in values:
        if not math.isfinite(v) or not 0.0 <= v <= 1.0:
            raise WptError(f"roughness {v!r} is outside [0, 1]")
    return values


def check_anisotropy(values: Sequence[float]) -> tuple[float, ...]:
    """Ladder anisotropy values: each in [0, 1] (Burley's a), at most MAX_ROWS of them."""
    values = tuple(float(v) for v in values)
    if not values:
        raise WptError("anisotropy: at least one value is needed")
    check_anisotropy_count(len(values))
    for v in values:
        if not math.isfinite(v) or not 0.0 <= v <= 1.0:
            raise WptError(f"anisotropy {v!r} is outside [0, 1]")
    return values


def check_anisotropy_count(n: int) -> int:
    """``n`` if a ladder may have that many anisotropy values (one image row each)."""
    return limits.check_cap("number of anisotropy values", n, limits.MAX_ROWS)


def parse_anisotropy(text: str) -> tuple[float, ...]:
    """The ladder's anisotropy values, in :func:`parse_roughness`'s syntax (A:B, A:B:N, a,b,...)."""
    return parse_roughness(text, "anisotropy", check_anisotropy_count, check_anisotropy)


def check_spp(spp: int) -> int:
    if isinstance(spp, bool) or not isinstance(spp, int) or spp <= 0:
        raise WptError(f"spp must be a positive integer (got {spp!r})")
    return limits.check_cap("spp", spp, limits.MAX_SPP)


_FILE_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
               (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def regular_file_problem(path: str | os.PathLike) -> str | None:
    """None if ``path`` is a regular file (symbolic links followed), else what it is instead:
    "not found", "is a directory", "is not a regular file (a FIFO)", "is a symbolic link loop"...
    Only stat is called, so a FIFO does not block."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return "not found (a symbolic link to a missing file)" if os.path.islink(path) else "not found"
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "is a symbolic link loop"
        return f"cannot be read ({exc.strerror or exc})"
    if stat.S_ISDIR(st.st_mode):
        return "is a directory"
    if not stat.S_ISREG(st.st_mode):
        kind = next((name for test, name in _FILE_KINDS if test(st.st_mode)), "a special file")
        return f"is not a regular file ({kind})"
    return None


def check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise WptError(f"seed must be an integer in [0, {MAX_SEED}] (got {seed!r})")
    return seed



# --------------------------------------------------------------------------------------------
# Roughness lists (shared with the CLI)
# --------------------------------------------------------------------------------------------


def _decimal_round(x: float) -> float:
    return round(x, 10) + 0.0  # + 0.0 turns -0.0 into 0.0


def parse_roughness(text: str, what: str = "roughness", check_count=None, check_values=None) -> tuple[float, ...]:
    """``A:B`` (step 0.1, both ends included), ``A:B:N`` (N evenly spaced values, both ends
    included) or a comma list ``a,b,c``. Values are rounded to 10 decimals to avoid float drift,
    so ``0.1:0.9`` gives exactly (0.1, 0.2, ..., 0.9). ``what`` names the values in messages;
    ``check_count`` and ``check_values`` default to the roughness checks."""
    check_count = check_count or check_rung_count
    check_values = check_values or check_roughness
    s = text.strip()

    def num(tok: str) -> float:
        try:
            v = float(tok)
        except ValueError:
            raise WptError(f"{what} {text!r}: {tok.strip()!r} is not a number") from None
        if not math.isfinite(v):
            raise WptError(f"{what} {text!r}: {tok.strip()!r} is not a finite number")
        return v

    if ":" in s:
        parts = s.split(":")
        if len(parts) not in (2, 3):
            raise WptError(f"{what} {text!r}: expected A:B or A:B:N")
        a, b = num(parts[0]), num(parts[1])
        if b < a:
            raise WptError(f"{what} range {text!r} is decreasing (A must be <= B)")
        for v in (a, b):  # before the count: a range beyond [0, 1] could be any length
            if not 0.0 <= v <= 1.0:
                raise WptError(f"{what} {v!r} is outside [0, 1]")
        if len(parts) == 2:
            steps = (b - a) / 0.1
            k = round(steps)
            if abs(steps - k) > 1e-6:
                raise WptError(f"{what} range {text!r}: B - A is not a multiple of the step 0.1 (use A:B:N)")
            check_count(k + 1)
            values = tuple(_decimal_round(a + 0.1 * i) for i in range(k + 1))
        else:
            try:
                count = int(parts[2])
            except ValueError:
                raise WptError(f"{what} range {text!r}: N {parts[2].strip()!r} is not an integer") from None
            if count <= 0:
                raise WptError(f"{what} range {text!r}: N must be a positive integer")
            check_count(count)  # before the list is built
            if count == 1:
                if a != b:
                    raise WptError(f"{what} range {text!r}: N = 1 needs A == B")
                values = (_decimal_round(a),)
            else:
                values = tuple(_decimal_round(a + (b - a) * i / (count - 1)) for i in range(count))
    else:
        check_count(s.count(",") + 1)
        toks = s.split(",")
        if not s or any(not t.strip() for t in toks):
            raise WptError(f"{what} {text!r}: empty value in list")
        values = tuple(_decimal_round(num(t)) for t in toks)
    return check_values(values)
