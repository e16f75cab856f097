"""Start-up of a whole ``wpt render`` process, and where it goes.

Prints the median wall time of ``wpt render --spp 1 --resolution 8x8`` (the default ladder, kernels
and tables already cached) over --runs processes, then, from one instrumented process, the seconds
of each phase: Python and the imports (numpy, Warp, wpt), Warp's initialization, building the
scene (icospheres), generating the kernel's Python functions, the module hash and the load of the
cached binary, the upload (BVH, pixel lists and tables from wpt's disk cache), the render and the
image files.

    python benchmarks/bench_startup.py [--runs 5]

The goal (issue "one lobe, one module"): a warm whole process at most 1.5 s on this machine.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time

PHASES = r"""
import time, sys
t = [("python start", time.perf_counter())]
def mark(name):
    t.append((name, time.perf_counter()))
import numpy
mark("import numpy")
import warp as wp
mark("import warp")
from wpt import cli
mark("import wpt.cli")
cli.init_warp_quietly()
mark("warp init")
from wpt import scene as sc
s = sc.with_resolution(sc.default_ladder(spp=1), 8, 8)
mark("build the scene")
from wpt.render import renderer as R
r = R.Renderer.__new__(R.Renderer)
mark("import the renderer")
kernel = R.get_kernel(R.scene_config(s), True)
mark("generate the kernel")
kernel.module.hash_module() if hasattr(kernel.module, "hash_module") else None
mark("hash the module")
r = R.Renderer(s, threads=2)
mark("upload and load the cached binary")
r.add_samples(0, 1)
mark("render")
from wpt.io import images
with __import__("tempfile").TemporaryDirectory() as d:
    images.write_exr(d + "/a.exr", r.image(), {})
    images.write_png_preview(d + "/a.png", r.image())
mark("write EXR and PNG")
for (a, ta), (b, tb) in zip(t, t[1:]):
    print(f"{b:>36} {tb - ta:6.3f} s")
print(f"{'total (after interpreter start)':>36} {t[-1][1] - t[0][1]:6.3f} s")
"""


def whole_process(runs: int) -> list[float]:
    times = []
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "wpt", "render", "--spp", "1", "--resolution", "8x8", "--out", out]
        subprocess.run(cmd, capture_output=True, check=True)  # kernels, BVH, pixel lists cached
        for _ in range(runs):
            t0 = time.perf_counter()
            subprocess.run(cmd, capture_output=True, check=True)
            times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="Whole-process runs (the median is printed).")
    args = ap.parse_args()
    times = whole_process(args.runs)
    print(f"wpt render --spp 1 --resolution 8x8, warm: median {statistics.median(times):.2f} s "
          f"(min {min(times):.2f}, max {max(times):.2f}, {args.runs} runs)")
    print(subprocess.run([sys.executable, "-c", PHASES], capture_output=True, text=True, check=True).stdout)


if __name__ == "__main__":
    main()
