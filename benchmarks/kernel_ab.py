"""Issue 14, third pass: this tree's fused kernels against those of main at d2395f3, in one process.

    mkdir -p /tmp/before && git archive d2395f3 fpm_core | tar -x -C /tmp/before && mv /tmp/before/fpm_core /tmp/before/fpm_before
    python benchmarks/kernel_ab.py --before /tmp/before [--resolution 448] [--rounds 30]

On a loaded machine fresh processes timed one after the other differ by ±25 %; two kernels called
alternately on the same state in one process see the same load, so the ratio of their best CPU
times is what the change did. Compared (one thread), after checking that both give identical
arrays: the dam break's pair terms and reversed self-coupling (two sweeps before, one after), its
weights kernel, and Poiseuille's gradients pass with the strain rate (a separate loop before).
The "before" calls use d2395f3's signatures; the script is tied to that comparison.
"""

from __future__ import annotations

import argparse
import sys
import time

import numba
import numpy as np

from fpm_core.operators import DEFAULT_MAX_CONDITION, _gradient_weights_2d
from fpm_core.passes import _first_pass, _pair_pass
from fpm_core.presets import preset
from fpm_core.scene import build_scene
from fpm_core.solver import FlowSolver
from fpm_core.timestep import resolve_time_step


def solver(case, resolution, steps):
    spec = preset(case, method="fpm", resolution=resolution)
    scene = build_scene(spec)
    s = FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
    for _ in range(steps):
        s.step()
    return s


def compare(name, particles, before, after, rounds):
    """Print the best CPU time of `rounds` alternated calls of each, per particle, and their ratio."""
    best = {"before": np.inf, "after": np.inf}
    for _ in range(rounds):
        for tag, fn in (("before", before), ("after", after)):
            c = time.process_time()
            fn()
            best[tag] = min(best[tag], time.process_time() - c)
    print(f"| {name}, N = {particles:,} | {best['before'] / particles * 1e9:.1f} | {best['after'] / particles * 1e9:.1f} "
          f"| {best['after'] / best['before']:.3f} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--before", required=True, help="folder holding d2395f3's fpm_core renamed fpm_before")
    p.add_argument("--resolution", type=int, default=448, help="Poiseuille's (448: 100 800 particles)")
    p.add_argument("--rounds", type=int, default=30)
    args = p.parse_args()
    sys.path.insert(0, args.before)
    from fpm_before import operators as old_operators, passes as old_passes, physics as old_physics

    numba.set_num_threads(1)
    print("| kernel | before ns/particle | after | after/before |\n|---|---|---|---|")
    s = solver("dam_break", 50, 200)
    rho, v = s.predicted()
    s.derivatives(s.x, v, rho)

    def weights_outputs(pair_weight):
        return [np.empty_like(s.weight), np.empty_like(s.active), np.empty_like(s.grad_weight), np.empty_like(s.dw_r),
                *([np.empty_like(s.pair_weight)] if pair_weight else []), np.empty_like(s.active_end),
                np.empty_like(s.condition), np.empty_like(s.status), np.empty_like(s.coverage)]

    common = (s.x, s.volume, s.h, s.box.length, s.start, s.index, s.kernel, s.method, DEFAULT_MAX_CONDITION)
    old = weights_outputs(False)  # with the separate self-coupling, W ΔV over the whole list for the fluid too
    old_weight, old_active, old_gw, old_dw_r, old_end = old[0], old[1], old[2], old[3], old[4]
    new = weights_outputs(True)
    compare("dam break, weights kernel", s.scene.count,
            lambda: old_operators._gradient_weights_2d(*common, 0, s._gradient_rows, *old),
            lambda: _gradient_weights_2d(*common, s.nf, s._gradient_rows, *new), args.rounds)

    terms = (s.c, s.body_force, s.nf, s._pair_symmetric, s._delta, s._correction, s.rho0, s._gamma, s._held_force,
             s.grad1[:0, 0], s._alpha, s._wall_alpha, *s._wall_force, s.surface)
    drho0, dv0 = np.random.default_rng(1).normal(size=s.nf), np.random.default_rng(2).normal(size=(s.nf, 2))
    out = {tag: (drho0.copy(), dv0.copy()) for tag in ("before", "after")}

    def pair_before():
        drho, dv = out["before"]
        old_passes._pair_pass(s.x, v, s.box.length, s.start, old_end, old_active, old_dw_r, s.p, rho, s.volume, s.h,
                              *terms, s.grad1[:, 2], drho, dv)
        old_physics.pressure_self_coupling(s.x, s.box.length, s.start, old_end, s.index, old_active, old_weight,
                                           old_gw, s.p, s.grad1[:, 2], rho, s.surface, s.nf, dv)

    def pair_after():
        drho, dv = out["after"]
        _pair_pass(s.x, v, s.box.length, s.start, s.active_end, s.active, s.dw_r, s.p, rho, s.volume, s.h, *terms,
                   True, s.grad_weight, s.pair_weight, s.grad1[:, 2], drho, dv)

    pair_before()
    pair_after()
    assert all(np.array_equal(a, b) for a, b in zip(out["before"], out["after"])), "the pair passes differ"
    compare("dam break, pair terms + self-coupling", s.scene.count, pair_before, pair_after, args.rounds)

    c = solver("poiseuille", args.resolution, 2)
    rho = c.predicted()[0]
    grad = {tag: np.empty_like(c.grad1) for tag in ("before", "after")}
    eps = {tag: np.empty_like(c.eps) for tag in ("before", "after")}
    drho, dv = np.empty_like(c.drho), np.empty_like(c.dv)
    first = (c.fields1, c.start, c.active_end, c.active, c.grad_weight, rho, c.body_force, c.nf, c._gradient_rows,
             False)

    def gradients_before():
        old_passes._first_pass(*first, grad["before"], drho, dv)
        old_physics.strain_rate(grad["before"][:, :2], eps["before"])

    def gradients_after():
        _first_pass(*first, grad["after"], eps["after"], drho, dv)

    gradients_before()
    gradients_after()
    assert np.array_equal(eps["before"], eps["after"]), "the strain rates differ"
    compare("Poiseuille, gradients + strain rate", c.scene.count, gradients_before, gradients_after, args.rounds)


if __name__ == "__main__":
    main()
