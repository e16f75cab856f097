"""The random walk's cost (wpt.core.bsdf.random_walk): mean number of bounces per walk and time per
walk, per NDF and alpha, over cosine-distributed mu_o with F = 1, in a small float32 kernel over
wpt's own walk (one Warp CPU launch: one thread).

    python benchmarks/bench_walk.py [--ndf ggx,beckmann]

``bench_ladder.py --multiscatter random-walk`` prints the same after its render figures.
"""

import argparse
import time

import numpy as np
import warp as wp

from wpt import _warp
from wpt.core import ndf as ndf_registry
from wpt.core.bsdf import microfacet, random_walk
from wpt.core.bsdf.material import MaterialIds, ids_record, params_record


def walk_lengths(ndfs, alphas=(0.1, 0.25, 0.5, 1.0), n=1 << 20):
    """Print the random walk's mean number of bounces and time per walk (float32, one thread) per
    NDF and alpha, over cosine-distributed mu_o, F = 1 (a small kernel over wpt's own walk)."""
    bundles = [ndf_registry.REGISTRY[x] for x in ndfs]
    lobe = microfacet.make_lobe(bundles)
    walk = random_walk.make_walk(lobe, bundles)

    @wp.kernel(enable_backward=False, module="unique")
    def orders(wo: wp.array(dtype=wp.vec3), ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=float),
               tab: wp.array2d(dtype=float), out: wp.array(dtype=int)):
        i = wp.tid()
        _wi, _w, k = walk.sample(wo[i], i, random_walk.MAX_ORDER, ids, par, 0, tab)
        out[i] = k

    rng = np.random.default_rng(0)
    mu = np.sqrt(rng.random(n))  # cosine-distributed
    wo = np.stack([np.sqrt(1 - mu * mu), np.zeros(n), mu], axis=1).astype(np.float32)
    print(f"\nrandom walk: mean bounces per walk (cosine-distributed mu_o, F = 1, {n} walks) and time per walk "
          "(float32, 1 thread)")
    print(f"{'ndf':9} {'alpha':>5} {'bounces':>8} {'us/walk':>8}")
    for j, name in enumerate(ndfs):
        for a in alphas:
            ids = ids_record("conductor", j, "vndf", "height-correlated", "one", "random-walk")
            par = params_record(a, (0, 0, 0), (0, 0, 0), (0, 0, 0), 1.5)[None, :].astype(np.float32)
            tab = ndf_registry.table_row(name, a)[None, :].astype(np.float32)
            args = [wp.array(wo, dtype=wp.vec3, device="cpu"), wp.array(ids, dtype=MaterialIds, device="cpu"),
                    wp.array(par, dtype=float, device="cpu"), wp.array(tab, dtype=float, device="cpu"),
                    wp.zeros(n, dtype=int, device="cpu")]
            wp.launch(orders, dim=1024, inputs=args[:4] + [args[4]], device="cpu")  # compile outside the timing
            t0 = time.perf_counter()
            wp.launch(orders, dim=n, inputs=args, device="cpu")
            wp.synchronize()
            dt = time.perf_counter() - t0
            print(f"{name:9} {a:5.2f} {args[4].numpy().mean():8.3f} {dt / n * 1e6:8.3f}")



if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ndf", default="ggx,beckmann")
    _warp.init()
    walk_lengths(ap.parse_args().ndf.split(","))
