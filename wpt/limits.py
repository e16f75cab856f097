"""Caps on the sizes a user can type, and the check of a run's memory against the machine's.

Every size that reaches a loop or an allocation (samples per pixel, rungs, pixels, curve samples,
perturbations, ladder values) is checked here before any work starts: first against its
documented cap (what the program can represent or would take days to run), then the estimated
memory of the run against the memory the machine has available. Both failures are one-line
:class:`~wpt.errors.WptError` messages naming the value. Importing it imports neither Warp nor
numpy (the CLI checks sizes before starting Warp).
"""

from __future__ import annotations

import os

from wpt.errors import WptError

#: Samples per pixel: the kernel's sample counter is a 32-bit int.
MAX_SPP = 2**31 - 1
#: Pixels per image side (the EXR and PNG writers take 32-bit sizes; 65536 is plenty).
MAX_SIDE = 65536
#: Pixels per image: 2**28 (16384 x 16384) is about 20 GB of render state.
MAX_PIXELS = 2**28
#: Ladder rungs (roughness values): 512 rungs of 128 px is the widest side.
MAX_RUNGS = 512
#: Samples along a curve (``wpt curves``) and values of other 1-D sweeps.
MAX_CURVE_SAMPLES = 1_000_000
#: Perturbed inputs per case of ``wpt stability``.
MAX_PERTURBATIONS = 1_000_000
#: Ladder rows: 256 rows of 256 px is the tallest side (the two row kinds only repeat beyond 2).
MAX_ROWS = 256
#: Path segments (``max_depth``, ``rr_depth``): the kernel's depth counter is a 32-bit int, and
#: a path of 4096 segments already takes 500 times the default's time.
MAX_DEPTH = 4096
#: Bytes of a scene file (TOML; meshes are separate files).
MAX_SCENE_FILE_BYTES = 64 * 2**20
#: Bytes one sphere of the ladder holds in memory (a 5-subdivision icosphere's vertices, normals
#: and faces, about 0.5 MB, and its share of the ray caster's data).
LADDER_SPHERE_BYTES = 2**20

#: CPU render threads (``--threads``): each is an OS thread, and past the cores they only add
#: switching; 1024 is more than any machine's cores.
MAX_THREADS = 1024
#: Bytes a progressive renderer of ``wpt converge`` keeps per pixel between its steps (sums,
#: counters, the camera's per-pixel lists; about 55 measured): one per sampler, and one per rung
#: for the furnace, which renders every sphere alone.
PROGRESSIVE_BYTES_PER_PIXEL = 64
#: Bytes per pixel of a ``wpt converge`` study besides its renderers and its rungs' masks (one
#: byte per rung): the reference, the latest image and the per-step error arrays.
CONVERGE_BYTES_PER_PIXEL = 256
#: Bytes per grid vertex of ``wpt heightfield`` (white noise, FFTs, heights, slopes, histogram
#: weights; about 51 measured).
HEIGHTFIELD_BYTES_PER_VERTEX = 96
#: Bytes per value of ``wpt curves``, one column (theta or an NDF's D) at one theta: the column,
#: the CSV text and the plot's path (about 60 measured).
CURVE_BYTES_PER_VALUE = 128
#: Bytes per pixel of ``wpt compare`` besides one byte per region's mask: both images, their
#: float64 copies, the per-pixel differences and the heatmaps (about 200 measured).
COMPARE_BYTES_PER_PIXEL = 320

#: Bytes a rendered pixel needs while it is rendered and written: the accumulators (sum, sum of
#: squares, counters), the per-pixel candidate lists, the image, variance and 8-bit copies.
RENDER_BYTES_PER_PIXEL = 160


def check_cap(what: str, value: int, cap: int) -> int:
    """``value`` if it is at most ``cap``, else a one-line error naming both."""
    if value > cap:
        raise WptError(f"{what} {value} is more than the maximum {cap}")
    return value


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (``MemAvailable`` of /proc/meminfo, else the
    free physical pages), or None where the system does not say."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def _gib(n: int) -> str:
    return f"{n / 2**30:.1f} GiB"


def check_memory(what: str, needed: int) -> None:
    """A one-line error when the estimated ``needed`` bytes exceed the memory available now."""
    have = available_memory()
    if have is not None and needed > have:
        raise WptError(f"{what} needs about {_gib(needed)} of memory; this machine has {_gib(have)} available")


def check_render_size(width: int, height: int, what: str = "image", memory: bool = True) -> None:
    """The size checks of one render: each side, the pixel count, then (unless ``memory`` is
    False: a scene file's camera, which ``--resolution`` may still change) the memory."""
    for side, n in (("width", width), ("height", height)):
        if n > MAX_SIDE:
            raise WptError(f"{what} {side} {n} is more than the maximum {MAX_SIDE} pixels")
    pixels = width * height
    if pixels > MAX_PIXELS:
        raise WptError(f"{what} of {width}x{height} = {pixels} pixels is more than the maximum "
                       f"{MAX_PIXELS} pixels")
    if memory:
        check_memory(f"{what} of {width}x{height}", pixels * RENDER_BYTES_PER_PIXEL)
