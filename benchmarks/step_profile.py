"""Wall time per solver step by kernel (issue 14): every Numba kernel and physics function the solver calls, timed.

    python benchmarks/step_profile.py [--case poiseuille] [--method fpm] [--resolution 448] [--steps 20] [--threads 2]

Wraps each Numba dispatcher in ``fpm_core.solver``'s namespace (and the ``fpm_core.physics``
functions it imports) in a wall-clock timer, takes 3 warm-up steps, then times ``--steps``
steps and prints ms per step and the share of each, largest first; "rest" is the Python of
``derivatives``/``step`` and the timers. Resolution 448 gives 100 800 particles in the channels.
"""

from __future__ import annotations

import argparse
import collections
import time

import numba
from numba.core.registry import CPUDispatcher

import fpm_core.solver as solver_module
from fpm_core.presets import preset
from fpm_core.scene import build_scene
from fpm_core.timestep import resolve_time_step


def timed_kernels(totals: dict) -> None:
    """Replace the solver module's kernels by timing wrappers that add to totals[name]."""
    def wrap(name, f):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            out = f(*args, **kwargs)
            totals[name] += time.perf_counter() - t0
            return out
        return timed

    for name in dir(solver_module):
        f = getattr(solver_module, name)
        if isinstance(f, CPUDispatcher) or getattr(f, "__module__", "") == "fpm_core.physics":
            setattr(solver_module, name, wrap(name, f))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", default="poiseuille")
    p.add_argument("--method", default="fpm")
    p.add_argument("--resolution", type=int, default=448)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    numba.set_num_threads(args.threads)
    totals: dict[str, float] = collections.defaultdict(float)
    timed_kernels(totals)
    spec = preset(args.case, method=args.method, resolution=args.resolution)
    scene = build_scene(spec)
    solver = solver_module.FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
    for _ in range(3):
        solver.step()
    totals.clear()
    t0 = time.perf_counter()
    for _ in range(args.steps):
        solver.step()
    wall = time.perf_counter() - t0
    n = scene.count
    print(f"{args.case}, {args.method}, {n:,} particles, {args.threads} threads: {1e3 * wall / args.steps:.2f} ms/step, "
          f"{1e9 * wall / args.steps / n:.0f} ns per particle-step, {n * args.steps / wall / 1e6:.2f} M particle-steps/s, "
          f"{solver.rebuilds} neighbour builds")
    for name, seconds in sorted(totals.items(), key=lambda kv: -kv[1]):
        print(f"  {name:28s} {1e3 * seconds / args.steps:8.3f} ms  {100 * seconds / wall:5.1f} %")
    print(f"  {'rest':28s} {1e3 * (wall - sum(totals.values())) / args.steps:8.3f} ms")


if __name__ == "__main__":
    main()
