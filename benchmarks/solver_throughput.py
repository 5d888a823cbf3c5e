"""Full solver step throughput (issue 6): particle-steps per second of whole leapfrog steps.

    python benchmarks/solver_throughput.py [--sizes 1e3 1e4 1e5 1e6] [--threads 1 2] [--repeat 5] [--dam]

Poiseuille preset (2D, h = 1.1 dx, viscous, periodic channel with wall rows) at the resolution
giving about N particles; SPH, CSPM and FPM on the same particles. Each number is the best of
--repeat timings of a few steps after a warm-up step; the methods are timed in turn inside
each repeat, so the FPM/SPH ratio compares numbers measured side by side. Then, each in a
fresh process: peak RSS per particle at the largest size (FPM), and the start-up time to
the end of the first step with an empty Numba cache (cold) and with the cache filled (warm).
``--dam`` adds the dam-break preset (50×50, FPM, one thread): mean time of a step and its state
check over 1000 steps, neighbour rebuilds included, and the wall time of 5 s simulated that it
implies (without frame output).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numba

from fpm_core.presets import preset
from fpm_core.scene import build_scene
from fpm_core.solver import FlowSolver, case_size
from fpm_core.timestep import resolve_time_step

METHODS = ("sph", "cspm", "fpm")


def resolution_for(n: float) -> int:
    """Even channel resolution R with about n particles (R/2 × R fluid plus R wall particles)."""
    return max(4, 2 * round((2.0 * n) ** 0.5 / 2.0))


def solver_for(case: str, method: str, resolution: int) -> FlowSolver:
    spec = preset(case, method=method, resolution=resolution)
    scene = build_scene(spec)
    return FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))


def steps_for(n: int) -> int:
    """Steps per timing: 10^6 particle-steps (about 0.5 s), at least three."""
    return int(min(1000, max(3, round(1e6 / n))))


def time_steps(solver: FlowSolver, steps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        solver.step()
    return time.perf_counter() - t0


def throughput(sizes, threads, repeat):
    rows = []
    for n_target in sizes:
        res = resolution_for(n_target)
        solvers = {m: solver_for("poiseuille", m, res) for m in METHODS}
        n = solvers["fpm"].scene.count
        steps = steps_for(n)
        for t in threads:
            numba.set_num_threads(t)
            best = {m: float("inf") for m in METHODS}
            for s in solvers.values():
                s.step()  # compile / load the cache, first neighbour list
            for _ in range(repeat):
                for m, s in solvers.items():
                    best[m] = min(best[m], time_steps(s, steps))
            rows.append({"particles": n, "threads": t, "steps": steps,
                         **{m: n * steps / best[m] for m in METHODS}})
        del solvers
    return rows


def peak_rss() -> int:
    """High-water RSS of this process in bytes (VmHWM: unlike ru_maxrss, not inherited across exec)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def child_rss(n_target: int, threads: int) -> dict:
    """In this (fresh) process: RSS after compiling on a small case, then peak RSS at n_target."""
    numba.set_num_threads(threads)
    small = solver_for("poiseuille", "fpm", 40)
    small.step()
    base = peak_rss()
    s = solver_for("poiseuille", "fpm", resolution_for(n_target))
    for _ in range(3):
        s.step()
    return {"particles": s.scene.count, "base_bytes": base, "peak_bytes": peak_rss()}


def child_first_step():
    """In this (fresh) process: set up the paper's Poiseuille case and take one step."""
    solver_for("poiseuille", "fpm", 40).step()


def run_child(args, env=None) -> tuple[float, str, float]:
    """Wall seconds, stdout and CPU seconds (user + system) of a fresh process running this script."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, __file__, *args], check=True, capture_output=True, text=True,
                         env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, out.stdout, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def start_times(repeat: int) -> dict:
    """Cold and warm start; the CPU time is what an idle machine would take (Numba compiles on one thread)."""
    with tempfile.TemporaryDirectory() as cache:
        env = {"NUMBA_CACHE_DIR": cache}
        cold, _, cold_cpu = run_child(["--child-first-step"], env)
        warm = min(run_child(["--child-first-step"], env)[0] for _ in range(repeat))
    return {"cold_s": cold, "cold_cpu_s": cold_cpu, "warm_s": warm}


def dam_break(steps: int = 1000) -> dict:
    """Step and state check, as in the run loop (frames not included)."""
    numba.set_num_threads(1)
    s = solver_for("dam_break", "fpm", 50)
    s.step()
    s.check()  # compiled (or loaded from the cache) before the clock starts, as the step is
    t0 = time.perf_counter()
    for _ in range(steps):
        s.step()
        s.check()
    wall = time.perf_counter() - t0
    spec = preset("dam_break", method="fpm", resolution=50, t_end=5.0)
    n_steps = case_size(spec).steps
    return {"particles": s.scene.count, "ms_per_step": 1e3 * wall / steps, "rebuilds": s.rebuilds,
            "steps_5s": n_steps, "wall_5s_s": wall / steps * n_steps}


def table(rows) -> str:
    out = ["| N | threads | steps | SPH Mps/s | CSPM Mps/s | FPM Mps/s | SPH ns/ps | CSPM ns/ps | FPM ns/ps | FPM/SPH |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rates = [r[m] for m in METHODS]
        ns = [1e9 / x for x in rates]
        out.append(f"| {r['particles']:,} | {r['threads']} | {r['steps']} | "
                   + " | ".join(f"{x / 1e6:.2f}" for x in rates) + " | "
                   + " | ".join(f"{x:.0f}" for x in ns) + f" | {r['sph'] / r['fpm']:.2f} |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e3, 1e4, 1e5, 1e6])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--dam", action="store_true", help="also time the dam-break preset")
    ap.add_argument("--child-rss", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--child-first-step", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_first_step:
        child_first_step()
        return
    if args.child_rss:
        print(json.dumps(child_rss(args.child_rss, max(args.threads))))
        return

    print(f"Poiseuille, full steps, best of {args.repeat} (Mps/s = 10^6 particle-steps/s, ns/ps = ns per "
          f"particle-step); load average before: {os.getloadavg()[0]:.1f}\n")
    print(table(throughput(args.sizes, args.threads, args.repeat)))
    print(f"\nload average after: {os.getloadavg()[0]:.1f}")
    rss = json.loads(run_child(["--child-rss", str(max(args.sizes)), "--threads", str(max(args.threads))])[1])
    n = rss["particles"]
    print(f"\nPeak RSS, FPM, {n:,} particles, {max(args.threads)} threads: {rss['peak_bytes'] / 2**20:.0f} MiB = "
          f"{rss['peak_bytes'] / n:.0f} B/particle ({(rss['peak_bytes'] - rss['base_bytes']) / n:.0f} B/particle "
          f"above the {rss['base_bytes'] / 2**20:.0f} MiB of a process that has compiled and run a small case)")
    st = start_times(args.repeat)
    print(f"\nFresh process to the end of its first step (Poiseuille, 40 across, FPM): cold (empty Numba cache) "
          f"{st['cold_s']:.1f} s ({st['cold_cpu_s']:.1f} s of CPU), warm (cache filled, best of {args.repeat}) {st['warm_s']:.2f} s")
    if args.dam:
        d = dam_break()
        print(f"\nDam break 50×50 ({d['particles']:,} particles incl. walls), FPM, 1 thread: {d['ms_per_step']:.3f} "
              f"ms/step with check over 1000 steps ({d['rebuilds']} neighbour rebuilds) -> {d['steps_5s']} steps "
              f"for 5 s = {d['wall_5s_s']:.1f} s without frame output")


if __name__ == "__main__":
    main()
