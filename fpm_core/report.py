"""The speed-vs-error study: every method × resolution on the viscous cases, against references.

Writes ``results.csv``, ``summary.md`` (table + observed convergence orders) and
``pareto.png`` (error against wall time, log-log, one line per method) into the output dir.
"""

from __future__ import annotations

import csv
import math
import platform
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .references import cavity_reference
from .solver import RunError
from .validation import cavity_case, cavity_profiles, channel_case

CASES = (("poiseuille", 0.1), ("couette", 0.1), ("cavity", 1.0))
METHODS = ("fpm", "cspm", "sph")
CHANNEL_RESOLUTIONS = (10, 20, 40, 80)
CAVITY_RESOLUTIONS = (10, 20, 40)


@dataclass(frozen=True)
class StudyRow:
    case: str
    method: str
    resolution: int
    particles: int
    steps: int
    wall_s: float
    max_error: float  # fraction of the velocity scale, at the final time; NaN if the run stopped
    rms_error: float
    note: str = ""


def _cavity_rms(result, spec) -> float:
    squares = []
    for profile, (coord, ours) in cavity_profiles(result, spec).items():
        ref_c, ref_v = cavity_reference(1.0, profile)
        squares.append((ours - np.interp(coord, ref_c, ref_v)) ** 2)
    return float(np.sqrt(np.mean(np.concatenate(squares))))


def measure(case: str, re: float, method: str, resolution: int, work: Path) -> StudyRow:
    """One study point; a run that stops is a row with NaN errors and the reason."""
    out = work / f"{case}_{method}_{resolution}"
    try:
        if case == "cavity":
            spec, result, row, _ = cavity_case(method, resolution, out, re=re)
            return StudyRow(case, method, resolution, row.particles, row.steps, row.wall_s, row.max_error,
                            _cavity_rms(result, spec))
        _, _, rows = channel_case(case, re, method, resolution, out)
        last = rows[-1]
        return StudyRow(case, method, resolution, last.particles, last.steps, last.wall_s, last.max_error,
                        last.rms_error)
    except RunError as err:
        return StudyRow(case, method, resolution, 0, err.step, math.nan, math.nan, math.nan, f"stopped: {err}")


def observed_order(rows: list[StudyRow]) -> float:
    """Least-squares slope of log(max error) against log(dx) over the runs that finished."""
    ok = [r for r in rows if np.isfinite(r.max_error) and r.max_error > 0]
    if len(ok) < 2:
        return math.nan
    return float(np.polyfit(np.log([1.0 / r.resolution for r in ok]), np.log([r.max_error for r in ok]), 1)[0])


def speed_vs_error(out_dir, cases=CASES, methods=METHODS, channel_resolutions=CHANNEL_RESOLUTIONS,
                   cavity_resolutions=CAVITY_RESOLUTIONS, progress=print) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: list[StudyRow] = []
    for case, re in cases:
        resolutions = cavity_resolutions if case == "cavity" else channel_resolutions
        for method in methods:
            for n in resolutions:
                rows.append(measure(case, re, method, n, out_dir / "runs"))
                progress(f"{case} {method} {n}: {rows[-1]}")
    with open(out_dir / "results.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(asdict(rows[0])))
        writer.writeheader()
        writer.writerows(asdict(r) for r in rows)
    _plot(rows, cases, methods, out_dir / "pareto.png")
    (out_dir / "summary.md").write_text(_markdown(rows, cases, methods))
    return out_dir / "summary.md"


def _markdown(rows, cases, methods) -> str:
    lines = ["# Speed against error", "",
             f"Machine: {platform.machine()}, {platform.processor() or 'cpu'}, Python {platform.python_version()}; "
             "one thread per run below 20 000 particles. Errors at the final time (0.5 s) as % of the velocity "
             "scale (steady peak, plate speed, lid speed), max and RMS over fluid particles (channels) or "
             "centreline points (cavity).", "",
             "| case | method | particles across | particles | steps | wall s | max error % | RMS % |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        err = f"{100 * r.max_error:.3f} | {100 * r.rms_error:.3f}" if np.isfinite(r.max_error) else f"– | – ({r.note[:60]})"
        wall = f"{r.wall_s:.2f}" if np.isfinite(r.wall_s) else "–"
        lines.append(f"| {r.case} | {r.method} | {r.resolution} | {r.particles} | {r.steps} | {wall} | {err} |")
    lines += ["", "Observed order of the max error in dx:", "", "| case | " + " | ".join(methods) + " |",
              "|---|" + "---|" * len(methods)]
    for case, _ in cases:
        orders = [observed_order([r for r in rows if r.case == case and r.method == m]) for m in methods]
        lines.append(f"| {case} | " + " | ".join(f"{o:.2f}" for o in orders) + " |")
    lines += ["", "![Pareto plot](pareto.png)", ""]
    return "\n".join(lines)


def _plot(rows, cases, methods, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(cases), figsize=(5 * len(cases), 4.2))
    for ax, (case, _) in zip(np.atleast_1d(axes), cases):
        for method, marker in zip(methods, "os^"):
            pts = [(r.wall_s, r.max_error, r.resolution) for r in rows
                   if r.case == case and r.method == method and np.isfinite(r.max_error)]
            if not pts:
                continue
            wall, err, res = zip(*pts)
            ax.loglog(wall, np.array(err) * 100, marker + "-", label=method.upper())
            for w, e, n in pts:
                ax.annotate(str(n), (w, e * 100), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("max error (% of velocity scale)")
        ax.set_title(case)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
