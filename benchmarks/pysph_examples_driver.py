"""PySPH side of ``benchmarks/pysph_compare.py --examples``: PySPH's own ``taylor_green`` and
``elliptical_drop`` examples, run to their end time, with the final particles returned.

Run only by the PySPH interpreter (it imports ``pysph``, which fpmflow's venv does not have)::

    /work/pysph-venv/bin/python benchmarks/pysph_examples_driver.py taylor_green --nx 50 --re 100 --tf 2
    /work/pysph-venv/bin/python benchmarks/pysph_examples_driver.py elliptical_drop --nx 40

Nothing of PySPH is copied or changed: the cases are ``pysph.examples.taylor_green.TaylorGreen``
(default scheme: transport velocity, TVFScheme, quintic spline, h = dx, c0 = 10 U, fixed dt)
and ``pysph.examples.elliptical_drop.EllipticalDrop`` (default scheme: WCSPH, Gaussian kernel,
hdx = 1.3, c0 = 1400 m/s, artificial viscosity α = 0.1, EPEC integrator, adaptive dt, t_end
0.0076 s), set through their own command-line options (``--nx``, ``--re``, ``--tf``). The
errors are computed by the caller from the returned positions and velocities, with fpmflow's
definitions, so that both codes are measured the same way. Wall times: ``solve_s`` is the time
loop (set-up and code generation excluded), ``setup_s`` the rest. The last line printed is JSON.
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
    p.add_argument("case", choices=["taylor_green", "elliptical_drop"])
    p.add_argument("--nx", type=int, required=True, help="particles across the unit square / per unit length")
    p.add_argument("--re", type=float, default=100.0, help="taylor_green: Reynolds number")
    p.add_argument("--tf", type=float, default=None, help="end time (default: the example's)")
    p.add_argument("--openmp", action="store_true", help="PySPH's OpenMP build (threads: OMP_NUM_THREADS)")
    args = p.parse_args(argv)

    import pysph

    if args.case == "taylor_green":
        from pysph.examples.taylor_green import TaylorGreen as App
        extra = ["--nx", str(args.nx), "--re", repr(args.re)]
    else:
        from pysph.examples.elliptical_drop import EllipticalDrop as App
        extra = ["--nx", str(args.nx)]
    if args.tf is not None:
        extra += ["--tf", repr(args.tf)]
    out_dir = tempfile.mkdtemp(prefix=f"pysph_{args.case}_")
    app = App(fname=args.case, output_dir=out_dir)
    t_setup = time.perf_counter()
    app.setup(["-q", "--disable-output", "-d", out_dir, "--openmp" if args.openmp else "--no-openmp", *extra])
    setup_s = time.perf_counter() - t_setup
    fluid = next(pa for pa in app.particles if pa.name == "fluid")
    real = fluid.tag == 0
    initial = {"x0": fluid.x[real].tolist(), "y0": fluid.y[real].tolist()}
    t0 = time.perf_counter()
    app.solver.solve(False)
    solve_s = time.perf_counter() - t0
    fluid = next(pa for pa in app.particles if pa.name == "fluid")
    real = fluid.tag == 0  # periodic ghost copies carry a non-zero tag
    sys.stdout.flush()
    print(json.dumps({
        "code": "PySPH", "version": pysph.__version__, "case": args.case, "scheme": app.options.scheme,
        "openmp": bool(args.openmp),
        "threads": int(os.environ.get("OMP_NUM_THREADS", "0") or 0) if args.openmp else 1,
        "fluid_particles": int(real.sum()), "steps": int(app.solver.count), "t": float(app.solver.t),
        "setup_s": setup_s, "solve_s": solve_s,
        "x": fluid.x[real].tolist(), "y": fluid.y[real].tolist(),
        "u": fluid.u[real].tolist(), "v": fluid.v[real].tolist(), **initial,
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
