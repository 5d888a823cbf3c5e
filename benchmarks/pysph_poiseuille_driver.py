"""PySPH side of benchmarks/pysph_compare.py: run PySPH's own Poiseuille example, timed.

Run only by the PySPH interpreter (it imports ``pysph``, which fpmflow's venv does not have)::

    /work/pysph-venv/bin/python benchmarks/pysph_poiseuille_driver.py --resolution 40 --steps 1000
    /work/pysph-venv/bin/python benchmarks/pysph_poiseuille_driver.py --resolution 40 --t-star 0.1

Nothing of PySPH is copied here: the case is ``pysph.examples.poiseuille.PoiseuilleFlow``
(transport-velocity formulation, ``TVFScheme``, quintic spline, h = dx, five ghost-wall rows
per plate, its own adaptive-free dt = min(CFL, viscous, force) limits), imported from the
installed package. Two things are changed, both through the example's own knobs:

* the module-level spacing ``dx`` (and ``h0 = hdx*dx``, ``ghost_extent = 5 dx``) is set to
  ``L/resolution`` so that the channel has ``resolution`` fluid particles across, like fpmflow;
* the periodic length ``Lx`` is set to ``lx_ratio * Ly`` (default 0.5, fpmflow's layout, instead
  of the example's 0.4) so that the fluid particle counts are equal.

The time loop is timed with a post-step callback: from the end of the first (warm-up) step to
the end of the last, so set-up, code generation/compilation and the initial acceleration
evaluation are excluded, as in ``fpm_core.bench``. The last line printed is JSON with the
timing, the parameters (F, nu, L) and the final fluid (y, u) for the error computation, which
the caller does against the Morris et al. (1997) series.

``--case dam_break`` instead runs PySPH's ``pysph.examples.dam_break_2d.DamBreak2D`` (default
scheme: WCSPH, Wendland quintic, hdx = 1.3, PEC integrator, adaptive dt, four layers of boundary
particles, a 1 × 2 column: 36 × 71 particles at dx = 1/35) with ``--dx`` chosen by the caller (and
the module-level h and m that the example derives from its default dx set for that dx), for
``--steps`` steps after one warm-up step (timing only).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--resolution", type=int, default=40, help="fluid particles across the channel")
    p.add_argument("--lx-ratio", type=float, default=0.5, help="periodic length / channel width")
    p.add_argument("--re", type=float, default=0.1)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--steps", type=int, help="time N steps after one warm-up step")
    g.add_argument("--t-star", type=float, help="run to t* = t nu / L^2 and report the profile")
    p.add_argument("--openmp", action="store_true", help="PySPH's OpenMP build (threads: OMP_NUM_THREADS)")
    p.add_argument("--output-dir", default=None)
    p.add_argument("--case", choices=["poiseuille", "dam_break"], default="poiseuille")
    p.add_argument("--dx", type=float, default=None, help="dam_break: particle spacing (m)")
    args = p.parse_args(argv)
    if args.case == "dam_break":
        return dam_break(args)

    import numpy as np
    import pysph
    from pysph.examples import poiseuille as ex

    width = 1.0  # the example's Ly = 2 d with d = 0.5
    ex.dx = width / args.resolution
    ex.h0 = ex.hdx * ex.dx
    ex.ghost_extent = 5 * ex.dx

    stamps: list[float] = []

    class Flow(ex.PoiseuilleFlow):
        def initialize(self):
            super().initialize()
            self.Lx = args.lx_ratio * self.Ly

        def post_step(self, solver):
            stamps.append(time.perf_counter())

    out_dir = args.output_dir or tempfile.mkdtemp(prefix="pysph_poiseuille_")
    app = Flow(fname="poiseuille_bench", output_dir=out_dir)
    argv_app = ["--re", repr(args.re), "-q", "--disable-output", "-d", out_dir,
                "--openmp" if args.openmp else "--no-openmp"]
    t_setup = time.perf_counter()
    # dt is the example's own; it is only known after set-up, so set tf / max-steps afterwards.
    app.setup(argv_app)
    solver = app.solver
    dt = float(solver.dt)
    nu, length = app.nu, app.Ly
    if args.steps is not None:
        solver.set_final_time(1e30)
        solver.set_max_steps(args.steps + 1)  # one warm-up step
    else:
        solver.set_final_time(args.t_star * length**2 / nu)
        solver.set_max_steps(1 << 31)
    setup_s = time.perf_counter() - t_setup
    t0 = time.perf_counter()
    solver.solve(False)
    total_s = time.perf_counter() - t0
    steps_timed = len(stamps) - 1
    loop_s = stamps[-1] - stamps[0] if steps_timed > 0 else float("nan")

    fluid = next(pa for pa in app.particles if pa.name == "fluid")
    channel = next(pa for pa in app.particles if pa.name == "channel")
    real = np.asarray(fluid.tag) == 0  # periodic ghost copies carry a non-zero tag
    n_fluid = int(real.sum())
    n_total = n_fluid + int((np.asarray(channel.tag) == 0).sum())
    result = {
        "code": "PySPH",
        "version": pysph.__version__,
        "scheme": "TVFScheme (transport velocity, Adami et al. 2013), QuinticSpline, hdx=1",
        "openmp": bool(args.openmp),
        "threads": int(os.environ.get("OMP_NUM_THREADS", "0") or 0) if args.openmp else 1,
        "resolution": args.resolution,
        "fluid_particles": n_fluid,
        "total_particles": n_total,
        "dt": dt,
        "dt_star": dt * nu / length**2,
        "steps": int(solver.count),
        "steps_timed": steps_timed,
        "setup_s": setup_s,
        "solve_s": total_s,
        "wall_s": loop_s,
        "particle_steps_per_s": n_total * steps_timed / loop_s if steps_timed > 0 else float("nan"),
        "t": float(solver.t),
        "t_star": float(solver.t) * nu / length**2,
        "force": float(app.fx),
        "nu": float(nu),
        "width": float(length),
        "re": float(app.re),
        "peak": float(app.fx) * length**2 / (8.0 * nu),
        "y": fluid.y[real].tolist() if args.t_star is not None else [],
        "u": fluid.u[real].tolist() if args.t_star is not None else [],
        "output_dir": out_dir,
    }
    sys.stdout.flush()
    print(json.dumps(result))
    return 0


def dam_break(args) -> int:
    import pysph
    from pysph.examples import dam_break_2d as ex

    if args.steps is None:
        raise SystemExit("dam_break: only --steps is supported")
    stamps: list[float] = []

    class Flow(ex.DamBreak2D):
        def post_step(self, solver):
            stamps.append(time.perf_counter())

    if args.dx is not None:
        # the example sets the particles' h and m from its module-level dx = 0.03 whatever --dx says
        # (h = 1.37 dx and m = 1.10 dx² ρ at dx = 1/35): set them for this dx, h = hdx dx as in its scheme
        ex.dx = args.dx
        ex.h = ex.hdx * args.dx
        ex.m = args.dx**2 * ex.ro
    out_dir = args.output_dir or tempfile.mkdtemp(prefix="pysph_dam_break_")
    app = Flow(fname="dam_break_bench", output_dir=out_dir)
    argv_app = ["-q", "--disable-output", "-d", out_dir, "--max-steps", str(args.steps + 1),
                "--openmp" if args.openmp else "--no-openmp"]
    if args.dx is not None:
        argv_app += ["--dx", repr(args.dx)]
    t_setup = time.perf_counter()
    app.setup(argv_app)
    setup_s = time.perf_counter() - t_setup
    solver = app.solver
    t0 = time.perf_counter()
    solver.solve(False)
    total_s = time.perf_counter() - t0
    steps_timed = len(stamps) - 1
    loop_s = stamps[-1] - stamps[0]
    fluid = next(pa for pa in app.particles if pa.name == "fluid")
    n_fluid = int((fluid.tag == 0).sum())
    n_total = sum(int((pa.tag == 0).sum()) for pa in app.particles)
    print(json.dumps({
        "code": "PySPH", "version": pysph.__version__, "case": "dam_break",
        "scheme": "WCSPHScheme, WendlandQuintic, hdx=1.3, PECIntegrator, adaptive dt",
        "openmp": bool(args.openmp),
        "threads": int(os.environ.get("OMP_NUM_THREADS", "0") or 0) if args.openmp else 1,
        "dx": float(app.dx), "fluid_particles": n_fluid, "total_particles": n_total,
        "steps": int(solver.count), "steps_timed": steps_timed, "setup_s": setup_s,
        "solve_s": total_s, "wall_s": loop_s, "t": float(solver.t), "dt": float(solver.dt),
        "particle_steps_per_s": n_total * steps_timed / loop_s,
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
