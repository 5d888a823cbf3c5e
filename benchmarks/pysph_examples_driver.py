"""PySPH side of ``benchmarks/pysph_compare.py --examples``: PySPH's own ``taylor_green``,
``elliptical_drop`` and ``cavity`` examples, run to their end time, with the final particles returned.

Run only by the PySPH interpreter (it imports ``pysph``, which fpmflow's venv does not have)::

    /work/pysph-venv/bin/python benchmarks/pysph_examples_driver.py taylor_green --nx 50 --re 100 --tf 2
    /work/pysph-venv/bin/python benchmarks/pysph_examples_driver.py elliptical_drop --nx 40
    /work/pysph-venv/bin/python benchmarks/pysph_examples_driver.py cavity --nx 64 --re 100 --frames-every 0.04 \
        --frames-from 8 --frames-out /tmp/pysph_cavity_64.npz

Nothing of PySPH is copied or changed: the cases are ``pysph.examples.taylor_green.TaylorGreen``
(default scheme: transport velocity, TVFScheme, quintic spline, h = dx, c0 = 10 U, fixed dt)
and ``pysph.examples.elliptical_drop.EllipticalDrop`` (default scheme: WCSPH, Gaussian kernel,
hdx = 1.3, c0 = 1400 m/s, artificial viscosity α = 0.1, EPEC integrator, adaptive dt, t_end
0.0076 s) and ``pysph.examples.cavity.LidDrivenCavity`` (default scheme: TVFScheme, quintic spline,
h = dx, c0 = 10 U, p_b = ρ0 c0², five rows of solid particles, unit cavity, U = 1, t_end 10 L/U), set
through their own command-line options (``--nx``, ``--re``, ``--tf``, ``--pfreq``). For the cavity the
frames written from ``--frames-from`` on (every ``--frames-every`` time units, through PySPH's own
output) are gathered into ``--frames-out`` (npz: per frame the fluid's and the solid's x, y, u, v, m,
rho, and t) for the caller to probe, since the steadiness is measured over the last frames. The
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
    p.add_argument("case", choices=["taylor_green", "elliptical_drop", "cavity"])
    p.add_argument("--nx", type=int, required=True, help="particles across the unit square / per unit length")
    p.add_argument("--re", type=float, default=100.0, help="taylor_green: Reynolds number")
    p.add_argument("--tf", type=float, default=None, help="end time (default: the example's)")
    p.add_argument("--openmp", action="store_true", help="PySPH's OpenMP build (threads: OMP_NUM_THREADS)")
    p.add_argument("--frames-every", type=float, default=0.04, help="cavity: time between written frames")
    p.add_argument("--frames-from", type=float, default=8.0, help="cavity: gather the frames from this time on")
    p.add_argument("--frames-out", default=None, help="cavity: npz file for the gathered frames")
    args = p.parse_args(argv)

    import pysph

    if args.case == "taylor_green":
        from pysph.examples.taylor_green import TaylorGreen as App
        extra = ["--nx", str(args.nx), "--re", repr(args.re)]
    elif args.case == "elliptical_drop":
        from pysph.examples.elliptical_drop import EllipticalDrop as App
        extra = ["--nx", str(args.nx)]
    else:
        from pysph.examples.cavity import LidDrivenCavity as App
        extra = ["--nx", str(args.nx), "--re", repr(args.re)]
    if args.tf is not None:
        extra += ["--tf", repr(args.tf)]
    out_dir = tempfile.mkdtemp(prefix=f"pysph_{args.case}_")
    app = App(fname=args.case, output_dir=out_dir)
    if args.case == "cavity":
        app.setup(["-q", "-d", out_dir, "--no-openmp", *extra])  # to learn the example's dt
        extra += ["--pfreq", str(max(1, round(args.frames_every / app.solver.dt)))]
        app = App(fname=args.case, output_dir=out_dir)
    output = [] if args.case == "cavity" else ["--disable-output"]
    t_setup = time.perf_counter()
    app.setup(["-q", *output, "-d", out_dir, "--openmp" if args.openmp else "--no-openmp", *extra])
    setup_s = time.perf_counter() - t_setup
    fluid = next(pa for pa in app.particles if pa.name == "fluid")
    real = fluid.tag == 0
    initial = {"x0": fluid.x[real].tolist(), "y0": fluid.y[real].tolist()}
    t0 = time.perf_counter()
    app.solver.solve(False)
    solve_s = time.perf_counter() - t0
    fluid = next(pa for pa in app.particles if pa.name == "fluid")
    real = fluid.tag == 0  # periodic ghost copies carry a non-zero tag
    frames = _gather_frames(out_dir, args.case, args.frames_from, args.frames_out) if args.case == "cavity" else 0
    sys.stdout.flush()
    print(json.dumps({
        "code": "PySPH", "version": pysph.__version__, "case": args.case, "scheme": app.options.scheme,
        "openmp": bool(args.openmp),
        "threads": int(os.environ.get("OMP_NUM_THREADS", "0") or 0) if args.openmp else 1,
        "fluid_particles": int(real.sum()), "steps": int(app.solver.count), "t": float(app.solver.t),
        "setup_s": setup_s, "solve_s": solve_s, "dt": float(app.solver.dt),
        "solid_particles": sum(int(pa.get_number_of_particles()) for pa in app.particles if pa.name == "solid"),
        "frames": frames, "frames_out": args.frames_out,
        "x": fluid.x[real].tolist(), "y": fluid.y[real].tolist(),
        "u": fluid.u[real].tolist(), "v": fluid.v[real].tolist(), **initial,
    }))
    return 0


def _gather_frames(out_dir: str, fname: str, t_from: float, npz: str | None) -> int:
    """The frames PySPH wrote at t ≥ t_from, as arrays ``{fluid,solid}_{x,y,u,v,m,rho}_K`` and ``t_K`` in ``npz``."""
    import numpy as np
    from pysph.solver.utils import get_files, load

    gathered = {}
    k = 0
    for name in get_files(out_dir, fname):
        data = load(name)
        t = float(data["solver_data"]["t"])
        if t < t_from - 1e-9:
            continue
        gathered[f"t_{k}"] = np.array(t)
        for array in ("fluid", "solid"):
            pa = data["arrays"][array]
            for prop in ("x", "y", "u", "v", "m", "rho"):
                gathered[f"{array}_{prop}_{k}"] = np.array(pa.get(prop), copy=True)  # a view of PySPH's buffer
        k += 1
    if npz is not None:
        np.savez_compressed(npz, frames=np.array(k), **gathered)
    return k


if __name__ == "__main__":
    raise SystemExit(main())
