"""Table 2 of Liu, Xie & Liu (2005): CPU time of SPH and FPM on the dam break, 1-5 s simulated.

    NUMBA_NUM_THREADS=1 python benchmarks/dam_break_table2.py [--seconds 1 2 3 4 5] [--methods sph fpm]

Runs the ``dam_break`` preset (50×50 fluid particles, the preset's stabilisers) once per method
to the largest time, single thread, and prints the wall-clock time at which each simulated
second was reached (read from the run's progress reports, compilation excluded by a short warm-up
run), and the process CPU time (what an idle machine would take). Both methods are measured in the
same process, so a shared machine loads them alike.
The paper (Table 2) gives, for 5 s simulated, FPM 1805 s and SPH 506 s. A run that stops early
(RunError) is reported with the time it reached.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numba

from fpm_core import preset
from fpm_core.solver import RunError, run

PAPER_5S = {"fpm": 1805.0, "sph": 506.0}


def timed(method: str, t_end: float, out_dir: str) -> tuple[dict[int, tuple[float, float]], float, str]:
    """(wall, process CPU) seconds at which each whole simulated second was passed, the time reached, the outcome."""
    spec = preset("dam_break", method=method, t_end=t_end)
    marks: dict[int, tuple[float, float]] = {}
    start, start_cpu = time.perf_counter(), time.process_time()
    reached = 0.0

    def progress(p):
        nonlocal reached
        reached = p.t
        for s in range(1, int(p.t + 1e-9) + 1):
            marks.setdefault(s, (time.perf_counter() - start, time.process_time() - start_cpu))

    try:
        run(spec, out_dir, progress=progress)
        outcome = "ok"
    except RunError as err:
        outcome = f"stopped: {err}"
    return marks, reached, outcome


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--methods", nargs="+", default=["sph", "fpm"])
    args = parser.parse_args()
    numba.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        for method in args.methods:  # warm-up: compile every kernel the run uses
            timed(method, 0.05, f"{tmp}/warm_{method}")
        rows = {}
        for method in args.methods:
            rows[method] = timed(method, float(max(args.seconds)), f"{tmp}/{method}")
    # wall time is the paper's "CPU time"; the process CPU time is what an idle machine's wall time would be
    print("| simulated (s) | " + " | ".join(f"{m.upper()} wall (s) | {m.upper()} process CPU (s)" for m in args.methods)
          + " | FPM/SPH (wall) |")
    print("|---|" + "---|" * (2 * len(args.methods) + 1))
    for s in args.seconds:
        cells = [rows[m][0].get(s, (None, None)) for m in args.methods]
        ratio = ""
        if {"fpm", "sph"} <= set(args.methods):
            f, p = rows["fpm"][0].get(s), rows["sph"][0].get(s)
            ratio = f"{f[0] / p[0]:.2f}" if f and p else "—"
        print(f"| {s} | " + " | ".join(f"{w:.1f} | {c:.1f}" if w else "— | —" for w, c in cells) + f" | {ratio} |")
    for m in args.methods:
        marks, reached, outcome = rows[m]
        paper = f"; paper for 5 s: {PAPER_5S[m]:.0f} s" if m in PAPER_5S else ""
        print(f"{m.upper()}: reached t = {reached:.3f} s, {outcome}{paper}")


if __name__ == "__main__":
    main()
