"""Free-surface flags inside the bulk of the dam break (issue 11), per detection option.

    NUMBA_NUM_THREADS=1 python benchmarks/free_surface_flags.py [--method fpm] [--scan] [--connected-air]
        [--threshold 0.65] [--continuity kernel] [--shifting 2] [--shifting-surface tangential]
        [--wall-alpha 0.1]
        [--t-end 8] [--times 1.45 6 7 8]

Runs the ``dam_break`` preset (50×50, its physics) with the free-surface detection changed as asked (and,
to measure what keeps particles apart, ``discretisation.continuity``, particle shifting of strength A or the
artificial viscosity with the walls),
stepping the solver as ``solver.run`` does (the state checks and the wall-crossing check every step).
At each t* of ``--times`` prints the flagged particles and those of them whose support is full,
Σ_j W_ij ΔV_j⁰ > 0.95 (physics.number_density, self and walls included: a flagged particle there is a
p = p(ρ0) hole in the bulk), those with no gap in their support (every point within 2h lies within dx of a
particle: a second, geometric measure of a full support), and the fastest fluid particle over t* 5–8 (issue 11: ≤ 2 √(gH0)).
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from numba import njit

from fpm_core import preset
from fpm_core.physics import _wet_nodes, number_density
from fpm_core.scene import build_scene
from fpm_core.solver import FlowSolver, RunError
from fpm_core.spec import CaseSpec, ParticleShifting
from fpm_core.timestep import resolve_time_step

FULL = 0.95  # the measure of issue 11 (kept fixed whatever the detection uses)
DEPTH, G = 25.0, 9.81  # the preset's H0 and g


def gapless(x, spacing, radius, fluid_count) -> np.ndarray:
    """Fluid particles whose disc of ``radius`` holds no point farther than ``spacing`` from every particle."""
    cell = spacing / 4.0
    lo = x.min(axis=0) - radius - 2.0 * cell
    shape = np.ceil((x.max(axis=0) + radius + 2.0 * cell - lo) / cell).astype(np.int64) + 1
    return _no_dry_node_within(x, lo, cell, ~_wet_nodes(x, lo, cell, spacing, shape[0], shape[1]), radius,
                               fluid_count)


@njit
def _no_dry_node_within(x, lo, cell, dry, radius, fluid_count):
    out = np.ones(fluid_count, dtype=np.bool_)
    span = int(math.ceil(radius / cell))
    for i in range(fluid_count):
        ua, ub = (x[i, 0] - lo[0]) / cell, (x[i, 1] - lo[1]) / cell
        for a in range(max(0, int(ua) - span), min(dry.shape[0], int(ua) + span + 2)):
            for b in range(max(0, int(ub) - span), min(dry.shape[1], int(ub) + span + 2)):
                if dry[a, b] and ((a - ua) ** 2 + (b - ub) ** 2) * cell * cell < radius * radius:
                    out[i] = False
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", default="fpm")
    ap.add_argument("--scan", action="store_true")
    ap.add_argument("--connected-air", action="store_true")
    ap.add_argument("--threshold", type=float)
    ap.add_argument("--continuity", choices=("method", "kernel"), default="method")
    ap.add_argument("--shifting", type=float, help="particle shifting strength A")
    ap.add_argument("--shifting-surface", choices=("interior", "tangential"), default="interior")
    ap.add_argument("--wall-alpha", type=float, default=0.0, help="artificial_viscosity.wall_alpha")
    ap.add_argument("--t-end", type=float, default=8.0)
    ap.add_argument("--times", type=float, nargs="*", default=[1.45, 6.0, 7.0, 8.0])
    args = ap.parse_args()
    base = preset("dam_break", method=args.method)
    change = {"scan": args.scan, "connected_air": args.connected_air}
    if args.threshold is not None:
        change["threshold"] = args.threshold
    spec = base.model_copy(update={
        "free_surface": base.free_surface.model_copy(update=change),
        "discretisation": base.discretisation.model_copy(update={"continuity": args.continuity}),
        "stabilisers": base.stabilisers.model_copy(update={
            "particle_shifting": None if args.shifting is None else ParticleShifting(
                strength=args.shifting, surface=args.shifting_surface),
            "artificial_viscosity": base.stabilisers.artificial_viscosity.model_copy(
                update={"wall_alpha": args.wall_alpha})})})
    spec = CaseSpec.model_validate(spec.model_dump())  # a change that does not apply is refused
    scene = build_scene(spec)
    dt = resolve_time_step(spec, float(scene.h.max()))
    scale = math.sqrt(DEPTH / G)
    solver = FlowSolver(spec, scene, dt)
    solver.derivatives(solver.x, solver.v, solver.rho)
    marks = sorted(args.times)
    late_fastest, outcome = 0.0, "ok"
    print(f"{args.method}, scan {args.scan}, connected_air {args.connected_air}, threshold "
          f"{spec.free_surface.threshold:g}, continuity {args.continuity}, shifting {args.shifting}, wall alpha "
          f"{args.wall_alpha:g}")
    print("t*     flagged  with Σ W ΔV⁰ > 0.95  with no gap within 2h")
    try:
        while solver.t < args.t_end * scale - 0.5 * dt:
            solver.step()
            solver.check()
            solver.check_walls()
            t_star = solver.t / scale
            if 5.0 <= t_star <= 8.0:
                late_fastest = max(late_fastest, solver.diagnostics()["max_speed"] / math.sqrt(G * DEPTH))
            if marks and t_star >= marks[0] - 0.5 * dt / scale:
                marks.pop(0)
                nf = solver.nf
                n = np.empty(nf)
                number_density(solver.x, solver.box.length, solver.start, solver.index, scene.volume, solver.h,
                               solver.kernel, np.zeros(nf, dtype=bool), nf, n)
                flagged = solver.surface
                full = gapless(solver.x, scene.spacing, 2.0 * float(solver.h.max()), nf)
                print(f"{t_star:5.2f}  {flagged.sum():7d}  {(flagged & (n > FULL)).sum():18d}  {(flagged & full).sum():21d}",
                      flush=True)
    except RunError as err:
        outcome = f"stopped at t* = {solver.t / scale:.3f}: {err}"
    print(f"fastest over t* 5-8: {late_fastest:.2f} sqrt(g H0); {outcome}")


if __name__ == "__main__":
    main()
