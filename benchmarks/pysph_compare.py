"""Side-by-side benchmark of fpmflow against PySPH on this machine, in one run.

    python benchmarks/pysph_compare.py --pysph-python /work/pysph-venv/bin/python \\
        [--steps 1000] [--resolution 40] [--re 0.1] [--t-star 0.1] [--threads 1,2] [--rounds 3] [--no-dam-break]

PySPH runs in its own interpreter (``--pysph-python``) through
``benchmarks/pysph_poiseuille_driver.py``, so fpmflow's venv needs no PySPH, and in the
environment this script was started with: without what importing fpm_core added
(``fpm_core.ENVIRONMENT_SET_ON_IMPORT``, OMP_WAIT_POLICY=PASSIVE), so its OpenMP build keeps its
own defaults. fpmflow runs in-process (``fpm_core.bench.bench`` for timing, ``fpm_core.run`` for
accuracy). Every process runs one after the other, never two at once.

Timing: every configuration (code, method, thread count) is timed once per round, ``--rounds``
rounds, the order reversed every other round so that a drift of the machine's load falls on
every configuration alike; tables give the median and range over rounds, and the speed ratio
is taken within each round (fpmflow against the fastest PySPH run of that round with the same
thread count, and against its fastest of any thread count), then its median and range.

Poiseuille (Re ``--re`` in both codes, PySPH through its example's own ``--re`` option; Mach 0.1
in both, fluid at rest at t = 0). Not the same work per particle: PySPH's example has ~25
neighbours per particle (quintic spline, h = dx), five ghost rows per plate and a neighbour
search every step, fpmflow ~13 (cubic spline, h = 1.1 dx), one wall row per plate and a reused
Verlet list.

* timing: the same number of steps in each code, timed after one warm-up step;
  particle-steps/s is given per fluid particle (the fluid counts are equal, so the ratio
  is the inverse ratio of the loop wall times);
* accuracy: each code runs with its own dt to the same dimensionless time t* = t ν / L²
  and its fluid u(y) is compared with the Morris et al. (1997) series
  (``fpm_core.references.poiseuille_series`` with that code's own F, ν, L); the error is
  the max over fluid particles, in % of the steady peak F L² / (8 ν).

Dam break (the like-for-like comparison; optional): PySPH's WCSPH ``dam_break_2d`` example at
dx = 1/35 (a 36 × 71 = 2556 particle column, four layers of boundary particles) against
``preset("dam_break", method="fpm", resolution=50)`` (2500 fluid particles, one wall row), a fixed
number of steps after a warm-up step, timing only, per fluid particle-step.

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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DRIVER = HERE / "pysph_poiseuille_driver.py"
PYSPH_DAM_DX = 1.0 / 35.0  # dam_break_2d's column is 1 m wide: 36 × 71 fluid particles at this dx
EXAMPLES_DRIVER = HERE / "pysph_examples_driver.py"


def pysph_versions(python: str) -> dict:
    code = ("import json, numpy, Cython, pysph, compyle, cyarray, platform;"
            "print(json.dumps({'pysph': pysph.__version__, 'numpy': numpy.__version__,"
            " 'cython': Cython.__version__, 'compyle': compyle.__version__,"
            " 'cyarray': getattr(cyarray, '__version__', '?'), 'python': platform.python_version()}))")
    out = subprocess.run([python, "-c", code], capture_output=True, text=True, env=pysph_env(1), check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def pysph_env(threads: int) -> dict:
    """The environment PySPH runs in: ours without what importing fpm_core added, nor our venv's paths.

    fpm_core sets OMP_WAIT_POLICY=PASSIVE for its own short parallel regions; PySPH's OpenMP build
    gets its own default (GNU OpenMP's spinning workers), which is 10-33 % faster for it on 2 threads.
    """
    import fpm_core

    added = fpm_core.ENVIRONMENT_SET_ON_IMPORT
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME", *added)}
    env["OMP_NUM_THREADS"] = str(threads)
    return env


def run_pysph(python: str, args: list[str], threads: int = 1, openmp: bool = False) -> dict:
    cmd = [python, str(DRIVER), *args] + (["--openmp"] if openmp else [])
    env = pysph_env(threads)
    omp = " ".join(f"{k}={v}" for k, v in sorted(env.items()) if k.startswith(("OMP_", "GOMP_")))
    print(f"# PySPH: {omp} {' '.join(cmd)}", file=sys.stderr, flush=True)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"PySPH driver failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def fpm_timing(case: str, scheme: str, resolution: int, steps: int, threads: int, **params) -> dict:
    """``scheme``: a study method name (fpm, fpm-dl, cspm, sph; fpm_core.report.SCHEMES); ``params``: preset's."""
    from fpm_core.bench import bench
    from fpm_core.report import SCHEMES

    method, blend = SCHEMES[scheme]
    if blend:
        params = {**params, "viscous_blend": blend}
    print(f"# fpmflow: bench({case!r}, {method!r}, {resolution}, {steps}, threads={threads}, **{params})",
          file=sys.stderr, flush=True)
    return bench(case, method, resolution, steps, threads, **params)


# ---- timing machinery shared by every comparison: interleaved rounds, medians, ratios per round ----

@dataclass(frozen=True)
class Job:
    """One timed configuration: ``run()`` returns a row with fluid_particles, total_particles, wall_s, steps."""

    code: str  # "PySPH" or "fpmflow"
    method: str
    threads: int
    run: Callable[[], dict]


def interleaved(jobs: list[Job], rounds: int) -> list[list[dict]]:
    """Run every job once per round, forwards in even rounds and backwards in odd ones; rows[job][round]."""
    rows: list[list[dict]] = [[] for _ in jobs]
    for r in range(rounds):
        order = range(len(jobs)) if r % 2 == 0 else reversed(range(len(jobs)))
        for j in order:
            rows[j].append({**jobs[j].run(), "round": r})
    return rows


def fluid_rate(r: dict) -> float:
    return r["fluid_particles"] * r.get("steps_timed", r["steps"]) / r["wall_s"]


def _median_range(values) -> str:
    v = np.asarray(values, dtype=float)
    return f"{np.median(v):.3g} ({v.min():.3g}–{v.max():.3g})"


def ratios_per_round(jobs: list[Job], rows: list[list[dict]], j: int, same_threads: bool = True) -> list[float]:
    """fpmflow's fluid rate over the fastest PySPH job of each round (with the same thread count, or any)."""
    refs = [q for q, job in enumerate(jobs) if job.code == "PySPH" and (job.threads == jobs[j].threads
                                                                         or not same_threads)]
    if jobs[j].code == "PySPH" or not refs:
        return []
    return [fluid_rate(rows[j][r]) / max(fluid_rate(rows[q][r]) for q in refs) for r in range(len(rows[j]))]


def timing_table(jobs: list[Job], rows: list[list[dict]], extra: dict[str, Callable[[Job], str]] | None = None) -> str:
    """Markdown: per job the median and range over rounds of wall time, fluid rate and the per-round ratios
    (against PySPH's fastest run with the same thread count, and against its fastest run of any)."""
    extra = extra or {}
    head = ["code", "method", "fluid particles", "total particles", "steps", "threads", "wall s",
            "fluid particle-steps/s (M)", "spread", *extra, "fpmflow/PySPH, same threads", "fpmflow/PySPH's best"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for j, job in enumerate(jobs):
        rs = rows[j]
        rates = [fluid_rate(r) / 1e6 for r in rs]
        spread = (max(rates) - min(rates)) / float(np.median(rates))
        ratios = [_median_range(x) if x else "" for x in (ratios_per_round(jobs, rows, j),
                                                          ratios_per_round(jobs, rows, j, same_threads=False))]
        cells = [job.code, job.method, str(rs[0]["fluid_particles"]), str(rs[0]["total_particles"]),
                 str(rs[0].get("steps_timed", rs[0]["steps"])), str(job.threads),
                 _median_range([r["wall_s"] for r in rs]), _median_range(rates), f"{100 * spread:.0f} %",
                 *(f(job) for f in extra.values()), *ratios]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def load_average() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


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
    return {"re": re, "t": t, "t_star": t * nu / width**2, "dt": dt, "dt_star": dt * nu / width**2, "steps": steps,
            "max_error": float(err.max()), "rms_error": float(np.sqrt(np.mean(err**2))), "run_s": wall,
            "force": spec.body_force[0], "nu": nu, "width": width}


def poiseuille_jobs(args, threads: list[int], methods: list[str]) -> list[Job]:
    R, N = args.resolution, args.steps
    base = ["--resolution", str(R), "--re", repr(args.re), "--steps", str(N)]
    py = args.pysph_python
    jobs = [Job("PySPH", "TVF (serial build)", 1, lambda: run_pysph(py, base))]
    if not args.no_openmp:
        jobs += [Job("PySPH", "TVF (OpenMP)", t, lambda t=t: {**run_pysph(py, base, threads=t, openmp=True),
                                                               "threads": t}) for t in threads]
    n_fluid = fpm_fluid_count("poiseuille", R)

    def fpm(m: str, t: int) -> dict:
        row = fpm_timing("poiseuille", m, R, N, t, re=args.re)
        return {**row, "fluid_particles": n_fluid, "total_particles": row["particles"]}

    return jobs + [Job("fpmflow", m.upper(), t, lambda m=m, t=t: fpm(m, t)) for m in methods for t in threads]


def dam_break_jobs(args, threads: list[int]) -> list[Job]:
    py = args.pysph_python
    base = ["--case", "dam_break", "--dx", repr(PYSPH_DAM_DX), "--steps", str(args.dam_steps)]
    jobs = [Job("PySPH", "WCSPH (serial build)", 1, lambda: run_pysph(py, base))]
    if not args.no_openmp:
        jobs += [Job("PySPH", "WCSPH (OpenMP)", t, lambda t=t: {**run_pysph(py, base, threads=t, openmp=True),
                                                                 "threads": t}) for t in threads]
    n_fluid = fpm_fluid_count("dam_break", 50)

    def fpm(t: int) -> dict:
        row = fpm_timing("dam_break", "fpm", 50, args.dam_steps, t)
        return {**row, "fluid_particles": n_fluid, "total_particles": row["particles"]}

    return jobs + [Job("fpmflow", "FPM", t, lambda t=t: fpm(t)) for t in threads]


def pysph_example(python: str, case: str, args: list[str]) -> dict:
    """Run PySPH's example ``case`` (pysph_examples_driver.py) in its own interpreter, one thread."""
    cmd = [python, str(EXAMPLES_DRIVER), case, *args]
    print(f"# PySPH: {' '.join(cmd)}", file=sys.stderr, flush=True)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=pysph_env(1))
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


def pysph_cavity_profiles(npz: Path, resolution: int, reference=None) -> tuple[np.ndarray, list[dict]]:
    """The centreline profiles of PySPH's cavity frames (pysph_examples_driver.py ``--frames-out``), probed as ours
    (validation.centreline_profiles: FPM, cubic spline, h = PROBE_H_OVER_DX dx, fluid and solid particles with
    volume m/ρ and their own velocities; the solid's are the prescribed ones, 0 or the lid's)."""
    from fpm_core.references import cavity_reference
    from fpm_core.validation import PROBE_H_OVER_DX, centreline_profiles

    data = np.load(npz)
    times, profiles = [], []
    for k in range(int(data["frames"])):
        def both(prop):
            return np.concatenate([data[f"fluid_{prop}_{k}"], data[f"solid_{prop}_{k}"]])
        position = np.column_stack([both("x"), both("y")])
        volume, velocity = both("m") / both("rho"), np.column_stack([both("u"), both("v")])
        times.append(float(data[f"t_{k}"]))
        profiles.append(centreline_profiles(position, volume, velocity, PROBE_H_OVER_DX / resolution, 1.0, 1.0,
                                            CAVITY_RE, reference or cavity_reference))
    return np.array(times), profiles


CAVITY_RE = 100.0


def cavity(python: str, resolution: int = 64, lid_times: float = 10.0, every: float = 0.04,
           fpm_out: Path | None = None, pysph_json: Path | None = None,
           fpm_variants: tuple[str, ...] = ("defaults",)) -> list[dict]:
    """Both codes' lid-driven cavity at Re 100 (PySPH's ``cavity`` example, TVF; fpmflow's
    ``cavity(re=100, frame="lagrangian")``), one thread each, to ``lid_times`` L/U with a frame every ``every``
    L/U, measured alike (validation.profile_steadiness over the last 2 L/U against the FD reference
    cavity_fd_reference.csv and Ghia et al. 1982). ``fpm_out``: finished runs of benchmarks/lagrangian_cavity.py
    (one per ``fpm_variants``, its variants; ``defaults``: the preset) to read instead of running;
    ``pysph_json``: the driver's output of an earlier PySPH run (its frames file must exist)."""
    import numba

    from fpm_core import run
    from fpm_core.output import Result
    from fpm_core.references import ghia_reference
    from fpm_core.validation import PROBE_H_OVER_DX, cavity_profiles, profile_steadiness

    sys.path.insert(0, str(HERE))
    from lagrangian_cavity import LID_TIME, variant

    numba.set_num_threads(1)
    if pysph_json is None:
        frames = Path(tempfile.mkdtemp(prefix="pysph_cavity_")) / "frames.npz"
        ps = pysph_example(python, "cavity", ["--nx", str(resolution), "--re", repr(CAVITY_RE), "--tf", repr(lid_times),
                                              "--frames-every", repr(every), "--frames-from", repr(lid_times - 2.0),
                                              "--frames-out", str(frames)])
    else:
        ps = json.loads(Path(pysph_json).read_text().strip().splitlines()[-1])
    runs = []
    for k, names in enumerate(fpm_variants):
        spec = variant(names.split("+"), resolution, lid_times * LID_TIME)
        spec = spec.model_copy(update={"output": spec.output.model_copy(update={
            "vtu": False, "every": max(1, round(every * LID_TIME / spec.time.dt)),
            "fields": ["density", "pressure", "kind", "volume"]})})
        if fpm_out is None:
            out = Path(tempfile.mkdtemp(prefix="fpm_cavity_"))
            result = run(spec, out)
        else:
            result = Result.open(fpm_out[k])
        runs.append((names, spec, result))
    rows = []
    for name, reference in (("FD reference", None), ("Ghia et al. 1982", ghia_reference)):
        ref_kw = {} if reference is None else {"reference": reference}
        t_ps, prof_ps = pysph_cavity_profiles(Path(ps["frames_out"]), resolution, reference)
        measured = [("PySPH " + ps["version"], t_ps, prof_ps, 1.0,
                     (ps["solve_s"], ps["fluid_particles"], ps["fluid_particles"] + ps["solid_particles"],
                      ps["steps"], ps["scheme"] + ", quintic, h = dx, 5 solid rows"))]
        for names, spec, result in runs:
            first = int(np.searchsorted(result.times, result.times[-1] - 2.0 * LID_TIME * (1.0 + 1e-9)))
            ours = [cavity_profiles(result, spec, k, h_over_dx=PROBE_H_OVER_DX, **ref_kw)
                    for k in range(first, len(result.times))]
            m, d = result.metadata, spec.discretisation
            bulk = spec.stabilisers.bulk_viscosity
            measured.append(("fpmflow", result.times[first:], ours, LID_TIME,
                             (m["wall_s"], m["fluid_particles"], m["particles"], m["n_steps"],
                              f"{d.method} ({names}), {d.kernel}, h = {d.h_over_dx:g} dx, 3 wall rows"
                              + (f", ζ/ρ = {bulk:.3g} m²/s" if bulk else ""))))
        for code, times, profiles, lid_time, cost in measured:
            steady = profile_steadiness(times, profiles, lid_time, CAVITY_RE, **ref_kw)
            wall, fluid, total, steps, scheme = cost
            rows.append({"reference": name, "code": code, "scheme": scheme, "fluid_particles": fluid,
                         "particles": total, "steps": steps, "t_lid_times": float(times[-1] / lid_time),
                         "wall_s": wall, "us_per_particle_step": 1e6 * wall / (total * steps), **steady})
    return rows


def print_cavity(rows: list[dict]) -> None:
    print("| reference | code | scheme | fluid / all particles | steps | to L/U | last frame u / v % | averaged "
          "(last 2 L/U) u / v % | change per L/U % | swing % | wall s | µs per particle-step (all particles) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['reference']} | {r['code']} | {r['scheme']} | {r['fluid_particles']} / {r['particles']} | "
              f"{r['steps']} | {r['t_lid_times']:.2f} | {100 * r['u']:.2f} / {100 * r['v']:.2f} | "
              f"{100 * r['u_averaged']:.2f} / {100 * r['v_averaged']:.2f} | {100 * r['change']:.2f} | "
              f"{100 * r['swing']:.2f} | {r['wall_s']:.0f} | {r['us_per_particle_step']:.2f} |")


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
    p.add_argument("--re", type=float, default=0.1, help="Reynolds number of both codes' Poiseuille runs")
    p.add_argument("--t-star", type=float, default=0.1, help="dimensionless time t nu / L^2 of the error")
    p.add_argument("--threads", default="1,2", help="thread counts to time, comma-separated")
    p.add_argument("--methods", default="fpm,fpm-dl,sph", help="fpmflow schemes (fpm, fpm-dl, cspm, sph)")
    p.add_argument("--rounds", type=int, default=3, help="interleaved timing rounds (median and range reported)")
    p.add_argument("--no-openmp", action="store_true", help="skip PySPH's OpenMP runs")
    p.add_argument("--no-dam-break", action="store_true")
    p.add_argument("--dam-steps", type=int, default=500)
    p.add_argument("--json", type=Path, default=None, help="also write all raw rows here")
    p.add_argument("--examples", action="store_true",
                   help="only the Taylor–Green vortex and the elliptical drop, error and cost side by side")
    p.add_argument("--cavity", type=int, default=None, metavar="N",
                   help="only the lid-driven cavity at Re 100, N² particles, both codes to 10 L/U (minutes)")
    p.add_argument("--cavity-fpm-variants", nargs="+", default=["defaults"],
                   help="--cavity: fpmflow's runs, as benchmarks/lagrangian_cavity.py names them (changes joined by +)")
    p.add_argument("--cavity-fpm-out", type=Path, nargs="+", default=None,
                   help="--cavity: read these finished benchmarks/lagrangian_cavity.py runs (one per variant)")
    p.add_argument("--cavity-pysph-json", type=Path, default=None,
                   help="--cavity: read this earlier pysph_examples_driver.py output instead of running PySPH")
    args = p.parse_args(argv)
    if args.cavity is not None or args.examples:
        from fpm_core.bench import machine_description

        pysph = pysph_versions(args.pysph_python)["pysph"]
        if args.cavity is not None:
            rows = cavity(args.pysph_python, args.cavity, fpm_out=args.cavity_fpm_out,
                          pysph_json=args.cavity_pysph_json, fpm_variants=tuple(args.cavity_fpm_variants))
            print_cavity(rows)
            footnote = f"Machine: {machine_description()}; PySPH {pysph}; one thread each."
        else:
            rows = examples(args.pysph_python)
            print_examples(rows)
            footnote = f"Machine: {machine_description()}; PySPH {pysph}."
        print()
        print(footnote)
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1))
        return 0
    threads = [int(t) for t in args.threads.split(",")]
    methods = args.methods.split(",")
    R, N = args.resolution, args.steps

    import numba

    import fpm_core
    from fpm_core.bench import machine_description

    info = {"machine": machine_description(), "pysph": pysph_versions(args.pysph_python),
            "fpmflow": {"fpmflow": fpm_core.__version__, "numba": numba.__version__, "numpy": np.__version__},
            "load_before": load_average()}

    # ---- Poiseuille, accuracy at the same t* (each code with its own dt; run once, not timed) ----
    acc_pysph = run_pysph(args.pysph_python, ["--resolution", str(R), "--re", repr(args.re),
                                              "--t-star", repr(args.t_star)])
    acc_pysph["max_error"], acc_pysph["rms_error"] = pysph_error(acc_pysph)
    acc_fpm = {m: fpm_accuracy(m, R, args.re, args.t_star, 1) for m in methods}

    # ---- timing: every configuration once per round, rounds interleaved ----
    pois_jobs = poiseuille_jobs(args, threads, methods)
    dam_jobs = [] if args.no_dam_break else dam_break_jobs(args, threads)
    rows = interleaved(pois_jobs + dam_jobs, args.rounds)
    pois_rows, dam_rows = rows[:len(pois_jobs)], rows[len(pois_jobs):]
    info["load_after"] = load_average()

    def error(job: Job) -> str:
        a = acc_pysph if job.code == "PySPH" else acc_fpm[job.method.lower()]
        return f"{100 * a['max_error']:.3f}"

    print()
    print(f"## Poiseuille, Re {args.re:g}, {R} fluid particles across, {N} timed steps, {args.rounds} rounds")
    print()
    print(f"Median (min–max) over {args.rounds} interleaved rounds. Error: max over fluid particles at "
          f"t* = t ν/L² = {args.t_star:g} against the Morris et al. (1997) series, % of the steady peak (each code "
          f"with its own dt). Ratios: fpmflow fluid-particle-steps/s over the fastest PySPH run of the same round "
          f"with the same thread count, and with any (> 1: fpmflow faster). Not the same work per particle: PySPH's example has ~25 "
          f"neighbours (quintic spline, h = dx), five ghost rows per plate and a neighbour search every step; "
          f"fpmflow ~13 neighbours (cubic spline, h = 1.1 dx), one wall row and a reused Verlet list.")
    print()
    print(timing_table(pois_jobs, pois_rows, {"error at t* (% peak)": error}))
    print()
    print(f"### Accuracy runs (to t* = {args.t_star:g}, 1 thread)")
    print()
    print("| code | method | Re | F | ν | L | dt | dt ν/L² | steps | t reached | max error (% peak) "
          "| RMS error (% peak) | run wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    a = acc_pysph
    print(f"| PySPH | TVF | {a['re']:g} | {a['force']:.4g} | {a['nu']:.3g} | {a['width']:g} | {a['dt']:.4g} "
          f"| {a['dt_star']:.3g} | {a['steps']} | {a['t']:.5g} | {100 * a['max_error']:.3f} "
          f"| {100 * a['rms_error']:.3f} | {a['solve_s']:.2f} |")
    for m, a in acc_fpm.items():
        print(f"| fpmflow | {m.upper()} | {a['re']:g} | {a['force']:.4g} | {a['nu']:.3g} | {a['width']:g} "
              f"| {a['dt']:.4g} | {a['dt_star']:.3g} | {a['steps']} | {a['t']:.5g} | {100 * a['max_error']:.3f} "
              f"| {100 * a['rms_error']:.3f} | {a['run_s']:.2f} |")

    if dam_jobs:
        print()
        print(f"## Dam break 2D, {args.dam_steps} timed steps after a warm-up step, {args.rounds} rounds "
              f"(timing only; the like-for-like comparison)")
        print()
        print(timing_table(dam_jobs, dam_rows))

    print()
    print(f"Machine: {info['machine']}; load average {info['load_before']} before, {info['load_after']} after; "
          f"PySPH {info['pysph']['pysph']} (Python {info['pysph']['python']}, numpy {info['pysph']['numpy']}, "
          f"Cython {info['pysph']['cython']}, compyle {info['pysph']['compyle']}; environment without "
          f"{', '.join(fpm_core.ENVIRONMENT_SET_ON_IMPORT) or 'nothing'} set by fpm_core); "
          f"fpmflow {info['fpmflow']['fpmflow']} (Python {platform.python_version()}, numba {info['fpmflow']['numba']}, "
          f"numpy {info['fpmflow']['numpy']}).")
    if args.json:
        strip = lambda r: {k: v for k, v in r.items() if k not in ("y", "u")}  # noqa: E731
        dump = lambda jobs, rows: [{"code": j.code, "method": j.method, "threads": j.threads,  # noqa: E731
                                    "rounds": [strip(r) for r in rs]} for j, rs in zip(jobs, rows)]
        args.json.write_text(json.dumps({"info": info, "accuracy": {"pysph": strip(acc_pysph), "fpmflow": acc_fpm},
                                         "poiseuille": dump(pois_jobs, pois_rows),
                                         "dam_break": dump(dam_jobs, dam_rows)}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
