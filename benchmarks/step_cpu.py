"""Process CPU time per particle-step of a preset's solver steps: for before/after ratios on a shared machine.

    python benchmarks/step_cpu.py [--case dam_break] [--method fpm] [--resolution 50] [--steps 1000] [--threads 1]

On a loaded machine the wall time of a step is mostly waiting for a core; the CPU time the
process got is the nearer measure of the work (one thread: with two, the spinning and waiting
of the parallel regions count too). Alternate fresh processes of two versions (the other
version's ``fpm_core`` first on ``PYTHONPATH``) and compare the rounds pairwise. Prints one line.
"""

from __future__ import annotations

import argparse
import os
import time

import numba

import fpm_core
from fpm_core.presets import preset
from fpm_core.scene import build_scene
from fpm_core.solver import FlowSolver
from fpm_core.timestep import resolve_time_step


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", default="dam_break")
    p.add_argument("--method", default="fpm")
    p.add_argument("--resolution", type=int, default=50)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    numba.set_num_threads(args.threads)
    spec = preset(args.case, method=args.method, resolution=args.resolution)
    scene = build_scene(spec)
    solver = FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
    solver.step()  # compiles, or loads the cache
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for _ in range(args.steps):
        solver.step()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    particle_steps = args.steps * scene.count
    print(f"{args.case} {args.method} N={scene.count} threads={args.threads} steps={args.steps}: "
          f"{cpu / particle_steps * 1e9:.0f} ns CPU, {wall / particle_steps * 1e9:.0f} ns wall per particle-step; "
          f"load {os.getloadavg()[0]:.1f}; fpm_core from {os.path.dirname(fpm_core.__file__)}")


if __name__ == "__main__":
    main()
