"""Each pass of the step of two versions of fpmflow on the same state, alternated in one process: per-pass ratios.

    mkdir -p /tmp/before && git archive REV fpm_core | tar -x -C /tmp/before && mv /tmp/before/fpm_core /tmp/before/fpm_before
    python benchmarks/kernel_ab.py --before /tmp/before [--case dam_break] [--resolution 50] [--warm-up 200]
        [--rounds 30]

On a loaded machine fresh processes timed one after the other differ by ±25 %; two kernels called
alternately on the same state in one process see the same load, so the ratio of their best CPU
times is what the change did. Both versions' solvers of the preset (``fpm_before`` from --before,
this tree's ``fpm_core``) take --warm-up steps, must then give the same Dρ/Dt and Dv/Dt bit for
bit, and each pass of the plan (``fpmflow explain CASE``) is called through the solver's own
method (``_PASSES``, so the kernels' signatures may differ between the versions), one thread.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time

import numba
import numpy as np


def solver(package: str, case: str, resolution: int, steps: int):
    """A solver of the FPM preset from ``package`` (fpm_core or fpm_before) after ``steps`` steps."""
    presets, scene_module, timestep = (importlib.import_module(f"{package}.{m}") for m in ("presets", "scene",
                                                                                           "timestep"))
    module = importlib.import_module(f"{package}.solver")
    spec = presets.preset(case, method="fpm", resolution=resolution)
    scene = scene_module.build_scene(spec)
    s = module.FlowSolver(spec, scene, timestep.resolve_time_step(spec, float(scene.h.max())))
    for _ in range(steps):
        s.step()
    return s, module._PASSES


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--before", required=True, help="folder holding the other version's fpm_core renamed fpm_before")
    p.add_argument("--case", default="dam_break")
    p.add_argument("--resolution", type=int, default=50)
    p.add_argument("--warm-up", type=int, default=200, help="steps before the passes are timed")
    p.add_argument("--rounds", type=int, default=30)
    args = p.parse_args()
    sys.path.insert(0, args.before)
    numba.set_num_threads(1)
    solvers = {tag: solver(package, args.case, args.resolution, args.warm_up)
               for tag, package in (("before", "fpm_before"), ("after", "fpm_core"))}
    states = {}
    for tag, (s, _) in solvers.items():
        rho, v = s.predicted()
        states[tag] = (rho, v)
        drho, dv = s.derivatives(s.x, v, rho)
        states[tag] += (drho.copy(), dv.copy())
    same = all(np.array_equal(a, b) for a, b in zip(states["before"], states["after"]))
    n = solvers["after"][0].scene.count
    print(f"{args.case} fpm N={n}, after {args.warm_up} steps, best CPU of {args.rounds} alternated calls, one "
          f"thread; Dρ/Dt, Dv/Dt the same bit for bit: {same}\n")
    print("| pass | before ns/particle | after | after/before |\n|---|---|---|---|")
    total = {"before": 0.0, "after": 0.0}
    for step_pass in solvers["after"][0].plan.passes:
        best = {"before": np.inf, "after": np.inf}
        for _ in range(args.rounds):
            for tag, (s, passes) in solvers.items():
                rho, v = states[tag][:2]
                start = time.process_time()
                passes[step_pass.key](s, s.x, v, rho)
                best[tag] = min(best[tag], time.process_time() - start)
        for tag in total:
            total[tag] += best[tag]
        print(f"| {step_pass.key} | {best['before'] / n * 1e9:.1f} | {best['after'] / n * 1e9:.1f} | "
              f"{best['after'] / best['before']:.3f} |")
    print(f"| all passes | {total['before'] / n * 1e9:.1f} | {total['after'] / n * 1e9:.1f} | "
          f"{total['after'] / total['before']:.3f} |")


if __name__ == "__main__":
    main()
