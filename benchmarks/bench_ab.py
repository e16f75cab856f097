"""A/B of two checkouts of wpt on the default ladder, in alternated processes.

Renders the default ladder (1152 x 256) with each checkout in turn, ``--pairs`` times, each render
in a fresh process that imports wpt from that checkout (``PYTHONPATH``), and prints per NDF the
median samples/s of each side and the median of the per-pair ratios (B / A): the machine's speed
drifts over minutes, so only ratios measured side by side compare. With one thread the render is
timed in CPU time (``time.process_time``), which other processes on the machine disturb less; with
more threads, in wall time. ``--cold`` instead times, in CPU time, the set-up of a renderer for a
one-NDF ladder with an empty Warp kernel cache (``WARP_CACHE_PATH``): the kernel's code generation
and compile (Warp's clang runs in the process), then a tiny upload.

    git worktree add ../wpt-base <commit>        # the baseline checkout
    python benchmarks/bench_ab.py ../wpt-base . [--ndf ggx,beckmann] [--spp 64] [--threads 1] [--pairs 7] [--cold]

Both checkouts must import with this interpreter (the same dependencies).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

RENDER = r"""
import sys, time
ndf, spp, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
from wpt import scene as sc
try:
    from wpt.render.renderer import Renderer
except ImportError:  # checkouts before the render package
    from wpt.render import Renderer
s = sc.default_ladder(ndf, tuple(round(0.1 * i, 10) for i in range(1, 10)), spp=spp)
r = Renderer(s, threads=threads)
r.add_samples(0, 8)  # warm-up pass
clock = time.process_time if threads == 1 else time.perf_counter
t0 = clock()
r.add_samples(8, spp)
print(s.camera.width * s.camera.height * (spp - 8) / (clock() - t0))
"""

COLD = r"""
import sys, time
from wpt import scene as S
try:
    from wpt.render.renderer import Renderer
except ImportError:
    from wpt.render import Renderer
s = S.with_resolution(S.default_ladder(sys.argv[1], (0.5,), spp=1), 16, 8)
t0 = time.process_time()
Renderer(s)
print(time.process_time() - t0)
"""


def run(checkout: Path, code: str, args: list[str], env_extra: dict | None = None) -> float:
    env = dict(os.environ, PYTHONPATH=str(checkout), **(env_extra or {}))
    out = subprocess.run([sys.executable, "-c", code, *args], cwd=checkout, env=env, capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip().splitlines()[-1])


def measure(checkout: Path, ndf: str, args) -> float:
    if not args.cold:
        return run(checkout, RENDER, [ndf, str(args.spp), str(args.threads)])
    with tempfile.TemporaryDirectory() as cache:
        return run(checkout, COLD, [ndf], {"WARP_CACHE_PATH": cache})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path, help="Checkout A (the baseline).")
    ap.add_argument("b", type=Path, help="Checkout B (the change).")
    ap.add_argument("--ndf", default="ggx,beckmann", help="NDFs, comma-separated.")
    ap.add_argument("--spp", type=int, default=64, help="Samples per pixel of each timed render (> 8).")
    ap.add_argument("--threads", type=int, default=1, help="Render threads (1: CPU time, else wall time).")
    ap.add_argument("--pairs", type=int, default=7, help="Alternated A/B pairs per NDF.")
    ap.add_argument("--cold", action="store_true", help="Time cold compiles (CPU seconds) instead of renders.")
    args = ap.parse_args()
    unit = "CPU s compile" if args.cold else "M samples/s"
    for ndf in args.ndf.split(","):
        if not args.cold:  # compile both kernels before timing
            for side in (args.a, args.b):
                run(side, RENDER, [ndf, "9", "1"])
        a, b = [], []
        for _ in range(args.pairs):
            a.append(measure(args.a, ndf, args))
            b.append(measure(args.b, ndf, args))
        scale = 1.0 if args.cold else 1e-6
        ratios = [y / x for x, y in zip(a, b)]
        print(f"{ndf}: A {statistics.median(a) * scale:.3f} {unit}, B {statistics.median(b) * scale:.3f} {unit}, "
              f"B/A median of {args.pairs} pairs {statistics.median(ratios):.3f} "
              f"(pairs {', '.join(f'{r:.2f}' for r in ratios)})")


if __name__ == "__main__":
    main()
