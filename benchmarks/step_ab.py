"""Whole solver steps of two versions of fpmflow in one process, alternated: the before/after ratio on a shared machine.

    mkdir -p /tmp/before && git archive REV fpm_core | tar -x -C /tmp/before && mv /tmp/before/fpm_core /tmp/before/fpm_before
    python benchmarks/step_ab.py --before /tmp/before [--case dam_break] [--resolution 50] [--steps 50] [--rounds 40]
        [--threads 1]

On a loaded machine fresh processes timed one after the other differ by ±25 %; here both
versions' solvers of the same preset (``fpm_before`` from --before, this tree's ``fpm_core``)
take --steps steps in turn, --rounds times, on --threads threads (one by default), and each round's
process CPU times (all threads) and wall times are compared: the median of the per-round ratios is
the change's effect, the load acting on both alike. Prints one line, with whether both end in the
same state bit for bit.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time

import numba
import numpy as np


def solver(package: str, case: str, method: str, resolution: int):
    """A solver of the preset from ``package`` (fpm_core or fpm_before), after one step (compiled)."""
    presets, scene_module, solver_module, timestep = (importlib.import_module(f"{package}.{m}")
                                                      for m in ("presets", "scene", "solver", "timestep"))
    spec = presets.preset(case, method=method, resolution=resolution)
    scene = scene_module.build_scene(spec)
    s = solver_module.FlowSolver(spec, scene, timestep.resolve_time_step(spec, float(scene.h.max())))
    s.step()
    return s


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--before", required=True, help="folder holding the other version's fpm_core renamed fpm_before")
    p.add_argument("--case", default="dam_break")
    p.add_argument("--method", default="fpm")
    p.add_argument("--resolution", type=int, default=50)
    p.add_argument("--steps", type=int, default=50, help="steps per round and version")
    p.add_argument("--rounds", type=int, default=40)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    sys.path.insert(0, args.before)
    numba.set_num_threads(args.threads)
    solvers = {tag: solver(package, args.case, args.method, args.resolution)
               for tag, package in (("before", "fpm_before"), ("after", "fpm_core"))}
    cpu = {tag: [] for tag in solvers}
    wall = {tag: [] for tag in solvers}
    for _ in range(args.rounds):
        for tag, s in solvers.items():
            start, wall_start = time.process_time(), time.perf_counter()
            for _ in range(args.steps):
                s.step()
            cpu[tag].append(time.process_time() - start)
            wall[tag].append(time.perf_counter() - wall_start)
    before, after = solvers["before"], solvers["after"]
    same = np.array_equal(before.x, after.x) and all(
        np.array_equal(a, b) for a, b in zip(before.predicted(), after.predicted()))
    ratios = np.array(cpu["after"]) / np.array(cpu["before"])
    wall_ratios = np.array(wall["after"]) / np.array(wall["before"])
    per_step = {tag: np.median(t) / args.steps / after.scene.count * 1e9 for tag, t in cpu.items()}
    rate = {tag: args.steps * after.scene.count / np.min(t) / 1e6 for tag, t in wall.items()}
    print(f"{args.case} {args.method} N={after.scene.count}, {args.rounds} rounds of {args.steps} steps, "
          f"{args.threads} thread(s): CPU ns per particle-step before {per_step['before']:.0f}, after "
          f"{per_step['after']:.0f} (medians); after/before per round: median {np.median(ratios):.3f}, range "
          f"{ratios.min():.3f}-{ratios.max():.3f}; wall time median {np.median(wall_ratios):.3f}, best round "
          f"{rate['before']:.2f} / {rate['after']:.2f} M particle-steps/s; same state bit for bit: {same}; load "
          f"{os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
