"""Side-by-side benchmark of fpmflow against PySPH on this machine, in one run.

    python benchmarks/pysph_compare.py --pysph-python /work/pysph-venv/bin/python \\
        [--steps 1000] [--resolution 40] [--t-star 0.1] [--threads 1,2] [--no-dam-break]

PySPH runs in its own interpreter (``--pysph-python``) through
``benchmarks/pysph_poiseuille_driver.py``, so fpmflow's venv needs no PySPH; fpmflow runs
in-process (``fpm_core.bench.bench`` for timing, ``fpm_core.run`` for accuracy). Every
process runs one after the other, never two at once.

Poiseuille (Re = 0.1, Mach 0.1 in both codes, fluid at rest at t = 0):

* timing: the same number of steps in each code, timed after one warm-up step;
  particle-steps/s is given per total particle (fluid + wall/ghost, as ``fpm_core.bench``
  counts) and per fluid particle (the fluid counts are equal, so the speed ratio on that
  column is the inverse ratio of the loop wall times);
* accuracy: each code runs with its own dt to the same dimensionless time t* = t ν / L²
  and its fluid u(y) is compared with the Morris et al. (1997) series
  (``fpm_core.references.poiseuille_series`` with that code's own F, ν, L); the error is
  the max over fluid particles, in % of the steady peak F L² / (8 ν).

Dam break (optional): PySPH's WCSPH ``dam_break_2d`` example at dx = 1/35 (35 × 70 = 2450
fluid particles) against ``preset("dam_break", method="fpm", resolution=50)`` (2500), a
fixed number of steps after a warm-up step, timing only.

Examples (``--examples``, instead of the above): PySPH's ``taylor_green`` (TVF, Re 100, 50 × 50,
t = 2) and ``elliptical_drop`` (WCSPH, dx = 0.025 m, t = 0.0076 s) examples through
``benchmarks/pysph_examples_driver.py``, against fpmflow's ``taylor_green`` and
``elliptical_drop`` presets at the same resolution; both codes' final particles are measured
by the same functions (``fpm_core.validation``), each code with its own dt, to its end time::

    python benchmarks/pysph_compare.py --pysph-python /work/pysph-venv/bin/python --examples
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DRIVER = HERE / "pysph_poiseuille_driver.py"
EXAMPLES_DRIVER = HERE / "pysph_examples_driver.py"


def pysph_versions(python: str) -> dict:
    code = ("import json, numpy, Cython, pysph, compyle, cyarray, platform;"
            "print(json.dumps({'pysph': pysph.__version__, 'numpy': numpy.__version__,"
            " 'cython': Cython.__version__, 'compyle': compyle.__version__,"
            " 'cyarray': getattr(cyarray, '__version__', '?'), 'python': platform.python_version()}))")
    out = subprocess.run([python, "-c", code], capture_output=True, text=True, env=_pysph_env(1), check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _pysph_env(threads: int) -> dict:
    """This environment without Python paths and without the threading settings fpm_core's import makes
    (OMP_WAIT_POLICY, ...): PySPH runs with its own defaults, OMP_NUM_THREADS = ``threads``."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")
           and not k.startswith(("OMP_", "GOMP_", "KMP_", "NUMBA_"))}
    env["OMP_NUM_THREADS"] = str(threads)
    return env


def run_pysph(python: str, args: list[str], threads: int = 1, openmp: bool = False) -> dict:
    cmd = [python, str(DRIVER), *args] + (["--openmp"] if openmp else [])
    print(f"# PySPH: OMP_NUM_THREADS={threads} {' '.join(cmd)}", file=sys.stderr, flush=True)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_pysph_env(threads))
    if proc.returncode != 0:
        raise RuntimeError(f"PySPH driver failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def fpm_timing(case: str, scheme: str, resolution: int, steps: int, threads: int) -> dict:
    """``scheme``: a study method name (fpm, fpm-dl, cspm, sph; fpm_core.report.SCHEMES)."""
    from fpm_core.bench import bench
    from fpm_core.report import SCHEMES

    method, blend = SCHEMES[scheme]
    params = {"viscous_blend": blend} if blend else {}
    print(f"# fpmflow: bench({case!r}, {method!r}, {resolution}, {steps}, threads={threads}, **{params})",
          file=sys.stderr, flush=True)
    return bench(case, method, resolution, steps, threads, **params)


def fpm_fluid_count(case: str, resolution: int) -> int:
    from fpm_core import preset

    spec = preset(case, resolution=resolution)
    return sum(b.counts[0] * b.counts[1] for b in spec.geometry.fluid)


def pysph_error(row: dict) -> tuple[float, float]:
    from fpm_core.references import poiseuille_series

    y = np.clip(np.asarray(row["y"]), 0.0, row["width"])
    ref = poiseuille_series(y, row["t"], force=row["force"], nu=row["nu"], width=row["width"])
    err = np.abs(np.asarray(row["u"]) - ref) / row["peak"]
    return float(err.max()), float(np.sqrt(np.mean(err**2)))


def fpm_accuracy(scheme: str, resolution: int, re: float, t_star: float, threads: int) -> dict:
    import time

    import numba

    from fpm_core import preset, run
    from fpm_core.report import SCHEMES
    from fpm_core.validation import channel_reference

    numba.set_num_threads(threads)
    method, blend = SCHEMES[scheme]
    spec = preset("poiseuille", re=re, method=method, resolution=resolution, viscous_blend=blend)
    walls = spec.geometry.walls
    width = walls[1].start[1] - walls[0].start[1]
    nu = spec.fluid.nu
    t_end = t_star * width**2 / nu
    spec = preset("poiseuille", re=re, method=method, resolution=resolution, t_end=t_end, viscous_blend=blend)
    spec = spec.model_copy(update={"output": spec.output.model_copy(update={"vtu": False})})
    print(f"# fpmflow: run(preset('poiseuille', re={re}, method={method!r}, resolution={resolution}, "
          f"t_end={t_end:g}))", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(prefix="fpm_pysph_cmp_") as out:
        start = time.perf_counter()
        result = run(spec, out)
        wall = time.perf_counter() - start
        t = float(result.times[-1])
        frame = result.frame(-1)
        fluid = frame["kind"] == 0
        y, u = frame["position"][fluid, 1], frame["velocity"][fluid, 0]
        ref, scale = channel_reference(spec, np.clip(y, 0.0, width), t)
        err = np.abs(u - ref) / scale
        steps = int(result.metadata["n_steps"])
    dt = float(spec.time.dt)
    return {"t": t, "t_star": t * nu / width**2, "dt": dt, "dt_star": dt * nu / width**2, "steps": steps,
            "max_error": float(err.max()), "rms_error": float(np.sqrt(np.mean(err**2))), "run_s": wall,
            "force": spec.body_force[0], "nu": nu, "width": width}


def _fmt_rate(x: float) -> str:
    return f"{x / 1e6:.3f} M"


def _fluid_rate(r: dict) -> float:
    return r["fluid_particles"] * r.get("steps_timed", r["steps"]) / r["wall_s"]


def _speed_ratio(r: dict, rows: list[dict]) -> str:
    """fpmflow's fluid-particle-steps/s over the fastest PySPH row with the same thread count."""
    if r["label"] == "PySPH":
        return ""
    refs = [q for q in rows if q["label"] == "PySPH" and q["threads"] == r["threads"]]
    return f"{_fluid_rate(r) / max(map(_fluid_rate, refs)):.2f}" if refs else "n/a"


def _timing_cells(r: dict) -> str:
    """The table cells up to the fluid rate, as "| code | method | ... | fluid rate |"."""
    return (f"| {r['label']} | {r['method']} | {r['fluid_particles']} | {r['total_particles']} "
            f"| {r.get('steps_timed', r['steps'])} | {r['threads']} | {r['wall_s']:.3f} "
            f"| {_fmt_rate(r['particle_steps_per_s'])} | {_fmt_rate(_fluid_rate(r))} |")


def pysph_example(python: str, case: str, args: list[str]) -> dict:
    """Run PySPH's example ``case`` (pysph_examples_driver.py) in its own interpreter, one thread."""
    cmd = [python, str(EXAMPLES_DRIVER), case, *args]
    print(f"# PySPH: {' '.join(cmd)}", file=sys.stderr, flush=True)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_pysph_env(1))
    if proc.returncode != 0:
        raise RuntimeError(f"PySPH example failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def pysph_taylor_green_errors(row: dict, re: float) -> tuple[float, float]:
    """(decay error, L1 error) of PySPH's final particles, as fpm_core.validation.taylor_green_errors."""
    from fpm_core.references import taylor_green_velocity

    x = np.column_stack([row["x"], row["y"]])
    ours, exact = np.column_stack([row["u"], row["v"]]), taylor_green_velocity(x, row["t"], re)
    peak = np.linalg.norm(exact, axis=1).max()
    decay = np.linalg.norm(ours, axis=1).max() / peak - 1.0
    return float(decay), float((np.linalg.norm(ours - exact, axis=1) / peak).mean())


def pysph_drop_errors(row: dict) -> dict[str, float]:
    """Semi-axes of PySPH's final particles against the ODE, as fpm_core.validation.elliptical_drop_errors."""
    from fpm_core.references import elliptical_drop_axes

    ref = elliptical_drop_axes(row["t"])
    stretch_x = max(row["x"]) / max(row["x0"])
    stretch_y = max(row["y"]) / max(row["y0"])
    return {"semi_major": stretch_y / ref.b[-1] - 1.0, "semi_minor": stretch_x / ref.a[-1] - 1.0}


def examples(python: str, tg_resolution: int = 50, re: float = 100.0, tg_t_end: float = 2.0,
             drop_resolution: int = 40) -> list[dict]:
    """Both codes on the Taylor–Green vortex and the elliptical drop, one after the other, one thread each."""
    import time

    import numba

    from fpm_core.validation import elliptical_drop_case, taylor_green_case

    numba.set_num_threads(1)
    rows = []
    tg = pysph_example(python, "taylor_green", ["--nx", str(tg_resolution), "--re", repr(re), "--tf", repr(tg_t_end)])
    decay, l1 = pysph_taylor_green_errors(tg, re)
    rows.append({"case": "Taylor–Green", "code": "PySPH", "scheme": tg["scheme"], "particles": tg["fluid_particles"],
                 "steps": tg["steps"], "t": tg["t"], "errors": {"decay": decay, "L1": l1}, "wall_s": tg["solve_s"]})
    with tempfile.TemporaryDirectory(prefix="fpm_pysph_examples_") as out:
        start = time.perf_counter()
        _, _, err = taylor_green_case(Path(out) / "tg", resolution=tg_resolution, re=re, t_end=tg_t_end)
        rows.append({"case": "Taylor–Green", "code": "fpmflow", "scheme": "fpm (preset taylor_green)",
                     "particles": err.particles, "steps": err.steps, "t": err.t,
                     "errors": {"decay": err.decay_error, "L1": err.l1_error}, "wall_s": err.wall_s,
                     "total_s": time.perf_counter() - start})
        drop = pysph_example(python, "elliptical_drop", ["--nx", str(drop_resolution)])
        rows.append({"case": "elliptical drop", "code": "PySPH", "scheme": drop["scheme"],
                     "particles": drop["fluid_particles"], "steps": drop["steps"], "t": drop["t"],
                     "errors": pysph_drop_errors(drop), "wall_s": drop["solve_s"]})
        _, _, ours = elliptical_drop_case(Path(out) / "drop", resolution=drop_resolution)
        rows.append({"case": "elliptical drop", "code": "fpmflow", "scheme": "fpm (preset elliptical_drop)",
                     "particles": ours["particles"], "steps": ours["steps"], "t": ours["t"],
                     "errors": {"semi_major": ours["semi_major"], "semi_minor": ours["semi_minor"]},
                     "wall_s": ours["wall_s"]})
    return rows


def print_examples(rows: list[dict]) -> None:
    print("| case | code | scheme | fluid particles | steps | t | error | wall s (1 thread) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        errors = "; ".join(f"{name} {100 * value:+.3f} %" if name != "L1" else f"L1 {100 * value:.3f} %"
                           for name, value in r["errors"].items())
        print(f"| {r['case']} | {r['code']} | {r['scheme']} | {r['particles']} | {r['steps']} | {r['t']:.4g} "
              f"| {errors} | {r['wall_s']:.1f} |")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pysph-python", required=True, help="interpreter of the venv that has pysph")
    p.add_argument("--steps", type=int, default=1000, help="timed steps (Poiseuille)")
    p.add_argument("--resolution", type=int, default=40, help="fluid particles across the channel")
    p.add_argument("--re", type=float, default=0.1)
    p.add_argument("--t-star", type=float, default=0.1, help="dimensionless time t nu / L^2 of the error")
    p.add_argument("--threads", default="1,2", help="thread counts to time, comma-separated")
    p.add_argument("--methods", default="fpm,fpm-dl,sph", help="fpmflow schemes (fpm, fpm-dl, cspm, sph)")
    p.add_argument("--no-openmp", action="store_true", help="skip PySPH's OpenMP runs")
    p.add_argument("--no-dam-break", action="store_true")
    p.add_argument("--dam-steps", type=int, default=500)
    p.add_argument("--json", type=Path, default=None, help="also write all raw rows here")
    p.add_argument("--examples", action="store_true",
                   help="only the Taylor–Green vortex and the elliptical drop, error and cost side by side")
    args = p.parse_args(argv)
    if args.examples:
        from fpm_core.bench import machine_description

        rows = examples(args.pysph_python)
        print_examples(rows)
        print()
        print(f"Machine: {machine_description()}; PySPH {pysph_versions(args.pysph_python)['pysph']}.")
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1))
        return 0
    threads = [int(t) for t in args.threads.split(",")]
    methods = args.methods.split(",")
    R, N = args.resolution, args.steps

    from fpm_core.bench import machine_description

    info = {"machine": machine_description(), "pysph": pysph_versions(args.pysph_python)}
    import numba

    import fpm_core
    info["fpmflow"] = {"fpmflow": fpm_core.__version__, "numba": numba.__version__, "numpy": np.__version__}

    # ---- Poiseuille, accuracy at the same t* (each code with its own dt) ----
    acc_pysph = run_pysph(args.pysph_python, ["--resolution", str(R), "--re", repr(args.re),
                                              "--t-star", repr(args.t_star)])
    acc_pysph["max_error"], acc_pysph["rms_error"] = pysph_error(acc_pysph)
    acc_fpm = {m: fpm_accuracy(m, R, args.re, args.t_star, 1) for m in methods}

    # ---- Poiseuille, timing: N steps after a warm-up step ----
    timing = []
    base = ["--resolution", str(R), "--re", repr(args.re), "--steps", str(N)]
    row = run_pysph(args.pysph_python, base)
    timing.append({**row, "label": "PySPH", "method": "TVF (serial build)"})
    if not args.no_openmp:
        for t in threads:
            try:
                row = run_pysph(args.pysph_python, base, threads=t, openmp=True)
                timing.append({**row, "label": "PySPH", "method": "TVF (OpenMP)", "threads": t})
            except RuntimeError as exc:
                print(f"# PySPH OpenMP with {t} threads failed: {exc}", file=sys.stderr)
    n_fluid_fpm = fpm_fluid_count("poiseuille", R)
    for m in methods:
        for t in threads:
            row = fpm_timing("poiseuille", m, R, N, t)
            timing.append({**row, "label": "fpmflow", "method": m.upper(), "fluid_particles": n_fluid_fpm,
                           "total_particles": row["particles"]})

    print()
    print(f"## Poiseuille, Re {args.re:g}, {R} fluid particles across, {N} timed steps")
    print()
    print(f"Error: max over fluid particles at t* = t ν/L² = {args.t_star:g} against the Morris et al. (1997) "
          f"series, % of the steady peak (each code with its own dt). Ratio: fpmflow fluid-particle-steps/s "
          f"over the fastest PySPH run with the same thread count (> 1: fpmflow faster).")
    print()
    print("| code | method | fluid particles | total particles | steps | threads | wall s | particle-steps/s "
          "| fluid particle-steps/s | error at t* (% peak) | fpmflow/PySPH |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in timing:
        err = acc_pysph["max_error"] if r["label"] == "PySPH" else acc_fpm[r["method"].lower()]["max_error"]
        print(f"{_timing_cells(r)} {100 * err:.3f} | {_speed_ratio(r, timing)} |")
    print()
    print(f"### Accuracy runs (to t* = {args.t_star:g}, 1 thread)")
    print()
    print("| code | method | F | ν | L | dt | dt ν/L² | steps | t reached | max error (% peak) | RMS error (% peak) "
          "| run wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    a = acc_pysph
    print(f"| PySPH | TVF | {a['force']:.4g} | {a['nu']:.3g} | {a['width']:g} | {a['dt']:.4g} | {a['dt_star']:.3g} "
          f"| {a['steps']} | {a['t']:.5g} | {100 * a['max_error']:.3f} | {100 * a['rms_error']:.3f} "
          f"| {a['solve_s']:.2f} |")
    for m, a in acc_fpm.items():
        print(f"| fpmflow | {m.upper()} | {a['force']:.4g} | {a['nu']:.3g} | {a['width']:g} | {a['dt']:.4g} "
              f"| {a['dt_star']:.3g} | {a['steps']} | {a['t']:.5g} | {100 * a['max_error']:.3f} "
              f"| {100 * a['rms_error']:.3f} | {a['run_s']:.2f} |")

    dam = []
    if not args.no_dam_break:
        dx = 1.0 / 35.0
        base = ["--case", "dam_break", "--dx", repr(dx), "--steps", str(args.dam_steps)]
        dam.append({**run_pysph(args.pysph_python, base), "label": "PySPH", "method": "WCSPH (serial build)"})
        if not args.no_openmp and 2 in threads:
            try:
                dam.append({**run_pysph(args.pysph_python, base, threads=2, openmp=True), "label": "PySPH",
                            "method": "WCSPH (OpenMP)", "threads": 2})
            except RuntimeError as exc:
                print(f"# PySPH dam break OpenMP failed: {exc}", file=sys.stderr)
        n_fluid = fpm_fluid_count("dam_break", 50)
        for t in threads:
            row = fpm_timing("dam_break", "fpm", 50, args.dam_steps, t)
            dam.append({**row, "label": "fpmflow", "method": "FPM", "fluid_particles": n_fluid,
                        "total_particles": row["particles"]})
        print()
        print(f"## Dam break 2D, {args.dam_steps} timed steps after a warm-up step (timing only)")
        print()
        print("| code | method | fluid particles | total particles | steps | threads | wall s | particle-steps/s "
              "| fluid particle-steps/s | fpmflow/PySPH |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for r in dam:
            print(f"{_timing_cells(r)} {_speed_ratio(r, dam)} |")

    print()
    print(f"Machine: {info['machine']}; "
          f"PySPH {info['pysph']['pysph']} (Python {info['pysph']['python']}, numpy {info['pysph']['numpy']}, "
          f"Cython {info['pysph']['cython']}, compyle {info['pysph']['compyle']}); "
          f"fpmflow {info['fpmflow']['fpmflow']} (Python {platform.python_version()}, numba {info['fpmflow']['numba']}, "
          f"numpy {info['fpmflow']['numpy']}).")
    if args.json:
        strip = lambda r: {k: v for k, v in r.items() if k not in ("y", "u")}  # noqa: E731
        args.json.write_text(json.dumps({"info": info, "accuracy": {"pysph": strip(acc_pysph), "fpmflow": acc_fpm},
                                         "timing": [strip(r) for r in timing], "dam_break": dam}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
