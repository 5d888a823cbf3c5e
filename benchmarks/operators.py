"""Operator throughput: neighbour search + local matrices + value and gradient of 4 fields.

    python benchmarks/operators.py [--sizes 1e4 1e5 1e6] [--threads 1 2] [--repeat 3]

2D, ±25 % perturbed grid, h = 1.1 dx. Prints particles per second for each method and the
FPM/SPH cost ratio on the same neighbours (the ratios are measured in one run).
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from fpm_core import find_neighbours
from fpm_core.kernels import SUPPORT, kernel_id
from fpm_core.neighbours import Box
from fpm_core.operators import _apply, _build_operators, method_id, local_operators


def _best(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure(n: int, threads: int, repeat: int):
    numba.set_num_threads(threads)
    side = int(round(np.sqrt(n)))
    rng = np.random.default_rng(0)
    dx = 1.0 / side
    g = (np.arange(side) + 0.5) * dx
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    x += rng.uniform(-0.25, 0.25, x.shape) * dx
    vol = np.full(len(x), dx * dx)
    h = np.full(len(x), 1.1 * dx)
    f = np.ascontiguousarray(rng.normal(size=(len(x), 4)))
    box = Box.from_periodic(None, 2)
    local_operators(x[:1000], vol[:1000], h[:1000])  # compile outside the timing
    t_nb = _best(lambda: find_neighbours(x, SUPPORT * h), repeat)
    nb = find_neighbours(x, SUPPORT * h)
    rows = {}
    for method in ("sph", "cspm", "fpm"):
        def step():
            parts = _build_operators(x, vol, h, box.length, nb.start, nb.index, kernel_id("cubic_spline"),
                                     method_id(method), 1e6, False)
            _apply(f, nb.start, nb.index, parts[0], parts[1], parts[2])
        rows[method] = _best(step, repeat)
    return len(x), t_nb, rows, nb.index.size / len(x)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print("| N | threads | neighbours/particle | search Mp/s | SPH Mp/s | CSPM Mp/s | FPM Mp/s | "
          "search+FPM ns/particle | FPM/SPH |")
    print("|---|---|---|---|---|---|---|---|---|")
    for threads in args.threads:
        for size in args.sizes:
            n, t_nb, rows, per = measure(int(size), threads, args.repeat)
            mps = {m: n / t / 1e6 for m, t in rows.items()}
            print(f"| {n:,} | {threads} | {per:.1f} | {n / t_nb / 1e6:.2f} | {mps['sph']:.2f} | {mps['cspm']:.2f} | "
                  f"{mps['fpm']:.2f} | {(t_nb + rows['fpm']) / n * 1e9:.0f} | {rows['fpm'] / rows['sph']:.2f} |",
                  flush=True)


if __name__ == "__main__":
    main()
