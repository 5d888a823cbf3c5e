"""The speed-vs-error study: every method × resolution on the viscous cases, against references.

Writes ``results.csv`` (errors in %, columns :data:`CSV_COLUMNS`; rewritten after every run,
so a stopped study keeps the rows of the runs that finished), ``summary.md`` (table + observed convergence orders) and ``pareto.png``
(error against wall time, log-log, one line per method) into the output dir, and each run's
files under ``runs/<case>_<method>_<resolution>/``.

:class:`StudySpec` describes a study as data (what the job service accepts);
:func:`study_size` counts its runs and particle-steps without running anything.
"""

from __future__ import annotations

import csv
import math
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Callable, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator

from .bench import machine_description
from .presets import MIN_CHANNEL_RESOLUTION
from .solver import Progress, RunError, case_size
from .validation import (
    cavity_case,
    cavity_spec,
    channel_case,
    channel_spec,
    taylor_green_case,
    taylor_green_pointwise_errors,
    taylor_green_spec,
)

CASES = (("poiseuille", 0.1), ("couette", 0.1), ("cavity", 1.0))
"""The default study's cases and their Reynolds numbers."""
OPTIONAL_CASES = (("taylor_green", 100.0),)
"""Cases a study may ask for beyond the defaults (Taylor–Green: Lagrangian, to t = 2, exact solution)."""
SCHEMES = {"fpm": ("fpm", 0.0), "fpm-dl": ("fpm", 1.0), "cspm": ("cspm", 0.0), "sph": ("sph", 0.0)}
"""Study method name -> (discretisation.method, discretisation.viscous_blend); "fpm-dl" is FPM
with the direct quadratic-fit Laplacian instead of the nested viscous term."""
METHODS = tuple(SCHEMES)
CHANNEL_RESOLUTIONS = (10, 20, 40, 80)
CAVITY_RESOLUTIONS = (10, 20, 40)
VORTEX_RESOLUTIONS = (20, 40)
MIN_VORTEX_RESOLUTION = 10
MIN_RESOLUTION, MAX_RESOLUTION = 4, 160
MAX_RESOLUTIONS = 16
"""At most this many resolutions per list in a :class:`StudySpec`."""

RESULT_FILES = ("summary.md", "results.csv", "pareto.png")

_RE = dict(CASES + OPTIONAL_CASES)


def resolution_field(case: str) -> str:
    """The :class:`StudySpec` field holding a case's resolutions."""
    return {"cavity": "cavity_resolutions", "taylor_green": "vortex_resolutions"}.get(case, "channel_resolutions")


def _vortex_resolution(n: int) -> int:
    if n < MIN_VORTEX_RESOLUTION:
        raise ValueError(f"a Taylor–Green resolution must be >= {MIN_VORTEX_RESOLUTION} (particles along each side)")
    return n


def _channel_resolution(n: int) -> int:
    if n % 2 or n < MIN_CHANNEL_RESOLUTION:
        raise ValueError(f"a channel resolution must be even and >= {MIN_CHANNEL_RESOLUTION} (particles across the "
                         f"channel)")
    return n


Resolution = Annotated[int, Field(ge=MIN_RESOLUTION, le=MAX_RESOLUTION)]


class StudySpec(BaseModel):
    """One speed-vs-error study: ``cases`` × ``methods`` × resolutions (channel cases use
    ``channel_resolutions``, the cavity ``cavity_resolutions``). Each case runs at its Reynolds
    number in :data:`CASES` and to t = 0.5 s. The defaults are the full study of
    ``fpmflow report speed-vs-error``."""

    model_config = ConfigDict(extra="forbid")

    cases: list[Literal["poiseuille", "couette", "cavity", "taylor_green"]] = Field(
        default_factory=lambda: [c for c, _ in CASES], min_length=1, max_length=len(_RE),
        description="cases to run (Re: poiseuille 0.1, couette 0.1, cavity 1, taylor_green 100, not run by default)")
    methods: list[Literal["fpm", "fpm-dl", "cspm", "sph"]] = Field(
        default_factory=lambda: list(METHODS), min_length=1, max_length=len(METHODS),
        description='approximation methods to compare ("fpm-dl": FPM with the direct Laplacian)')
    channel_resolutions: list[Annotated[Resolution, AfterValidator(_channel_resolution)]] = Field(
        default_factory=lambda: list(CHANNEL_RESOLUTIONS), min_length=1, max_length=MAX_RESOLUTIONS,
        description=f"particles across the channel (even, {MIN_CHANNEL_RESOLUTION}..{MAX_RESOLUTION}) for poiseuille/couette")
    cavity_resolutions: list[Resolution] = Field(
        default_factory=lambda: list(CAVITY_RESOLUTIONS), min_length=1, max_length=MAX_RESOLUTIONS,
        description=f"particles across the cavity ({MIN_RESOLUTION}..{MAX_RESOLUTION})")
    vortex_resolutions: list[Annotated[Resolution, AfterValidator(_vortex_resolution)]] = Field(
        default_factory=lambda: list(VORTEX_RESOLUTIONS), min_length=1, max_length=MAX_RESOLUTIONS,
        description=f"particles along each side ({MIN_VORTEX_RESOLUTION}..{MAX_RESOLUTION}) for taylor_green")

    @field_validator("cases", "methods", "channel_resolutions", "cavity_resolutions", "vortex_resolutions")
    @classmethod
    def _unique(cls, values: list) -> list:
        seen = set()
        for v in values:
            if v in seen:
                raise ValueError(f"{v!r} is listed twice")
            seen.add(v)
        return values

    def case_list(self) -> list[tuple[str, float]]:
        """``(case, Re)`` pairs, as :func:`speed_vs_error` takes them."""
        return [(c, _RE[c]) for c in self.cases]


@dataclass(frozen=True)
class RunSize:
    case: str
    re: float
    method: str
    resolution: int
    particles: int
    steps: int
    t_end: float

    @property
    def label(self) -> str:
        return f"{self.case} {self.method} {self.resolution}"

    @property
    def particle_steps(self) -> int:
        return self.particles * self.steps


@dataclass(frozen=True)
class StudySize:
    runs: int
    particle_steps: int  # sum over the runs of particles × time steps
    particles: int  # of the largest run
    steps: int  # of the longest run
    items: tuple[RunSize, ...]


def _study_spec(case: str, re: float, method: str, n: int):
    base, blend = SCHEMES[method]
    if case == "cavity":
        return cavity_spec(base, n, re=re, viscous_blend=blend)
    if case == "taylor_green":
        return taylor_green_spec(base, n, re=re, viscous_blend=blend)
    return channel_spec(case, re, base, n, viscous_blend=blend)


def _plan(cases, methods, channel_resolutions, cavity_resolutions, vortex_resolutions=VORTEX_RESOLUTIONS
          ) -> list[RunSize]:
    out = []
    lists = {"channel_resolutions": channel_resolutions, "cavity_resolutions": cavity_resolutions,
             "vortex_resolutions": vortex_resolutions}
    for case, re in cases:
        for method in methods:
            for n in lists[resolution_field(case)]:
                spec = _study_spec(case, re, method, n)
                size = case_size(spec)
                out.append(RunSize(case, re, method, int(n), int(size.particles), int(size.steps),
                                   float(spec.time.t_end)))
    return out


def study_size(spec: StudySpec) -> StudySize:
    """Runs, particle-steps and the largest run of a study, counted with ``case_size`` (no solver run)."""
    items = _plan(spec.case_list(), spec.methods, spec.channel_resolutions, spec.cavity_resolutions,
                  spec.vortex_resolutions)
    return StudySize(runs=len(items), particle_steps=sum(r.particle_steps for r in items),
                     particles=max(r.particles for r in items), steps=max(r.steps for r in items),
                     items=tuple(items))


@dataclass(frozen=True)
class StudyProgress:
    """What the progress callback of :func:`speed_vs_error` receives: once when a run starts
    (``run`` and ``row`` None), with the solver's :class:`~fpm_core.Progress` of the current
    run as ``run`` while it runs, and once when it has finished (``row`` set, ``runs_done``
    counting it). ``eta_s`` weighs the runs by their particle-steps."""

    runs_done: int
    runs_total: int
    label: str  # the current (or just finished) run, e.g. "poiseuille fpm 20"
    wall_s: float  # since the study started
    eta_s: float | None
    t: float  # simulated time of the current run (0 before it starts, t_end once it has finished)
    t_end: float  # end time of the current run
    run: Progress | None = None
    row: "StudyRow | None" = None

    def __str__(self) -> str:
        if self.row is not None:
            return f"{self.label}: {self.row}"
        where = f" step {self.run.step}/{self.run.n_steps}" if self.run is not None else ""
        return f"{self.label}: run {self.runs_done + 1} of {self.runs_total}{where}"


def _print_finished(p: StudyProgress) -> None:
    if p.row is not None:
        print(p)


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


def measure(case: str, re: float, method: str, resolution: int, work: Path,
            progress: Callable[[Progress], None] | None = None) -> StudyRow:
    """One study point; a run that stops is a row with NaN errors and the reason. An exception
    raised by ``progress`` (the solver's callback) stops the run and is let out."""
    out = work / f"{case}_{method}_{resolution}"
    base, blend = SCHEMES[method]
    try:
        if case == "taylor_green":
            spec, result, row = taylor_green_case(out, progress=progress, method=base, resolution=resolution,
                                                  viscous_blend=blend)
            err = taylor_green_pointwise_errors(result, spec)
            return StudyRow(case, method, resolution, row.particles, row.steps, row.wall_s, float(err.max()),
                            float(np.sqrt(np.mean(err**2))))
        if case == "cavity":
            _, _, row, _ = cavity_case(base, resolution, out, re=re, progress=progress, viscous_blend=blend)
            return StudyRow(case, method, resolution, row.particles, row.steps, row.wall_s, row.max_error,
                            row.rms_error)
        _, _, rows = channel_case(case, re, base, resolution, out, progress=progress, viscous_blend=blend)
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
                   cavity_resolutions=CAVITY_RESOLUTIONS,
                   progress: Callable[[StudyProgress], Any] | None = None,
                   vortex_resolutions=VORTEX_RESOLUTIONS, resume: bool = False) -> Path:
    """Run the study into ``out_dir``; returns the path of ``summary.md``.

    ``progress`` gets :class:`StudyProgress` objects (default: print a line per finished run).
    An exception it raises stops the study (at the current run's next step batch) and is let
    out; ``results.csv`` then holds the runs that finished. ``resume``: the runs already in
    ``results.csv`` are kept, not run again.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    progress = _print_finished if progress is None else progress
    plan = _plan(cases, methods, channel_resolutions, cavity_resolutions, vortex_resolutions)
    total = sum(r.particle_steps for r in plan) or 1
    finished = {(r.case, r.method, r.resolution): r for r in _read_csv(out_dir / "results.csv")} if resume else {}
    start = time.perf_counter()
    done_work = kept_work = 0
    rows: list[StudyRow] = []

    def emit(item: RunSize, run: Progress | None = None, row: StudyRow | None = None) -> None:
        wall = time.perf_counter() - start
        work = done_work + (item.particle_steps * run.step / run.n_steps if run is not None and run.n_steps else 0)
        eta = wall * (total - work) / (work - kept_work) if work > kept_work else None
        t = run.t if run is not None else (item.t_end if row is not None else 0.0)
        progress(StudyProgress(len(rows), len(plan), item.label, wall, eta, t, item.t_end, run, row))

    for item in plan:
        row = finished.get((item.case, item.method, item.resolution))
        if row is None:
            emit(item)
            row = measure(item.case, item.re, item.method, item.resolution, out_dir / "runs",
                          progress=lambda p, item=item: emit(item, run=p))
        else:
            kept_work += item.particle_steps
        rows.append(row)
        done_work += item.particle_steps
        _write_csv(rows, out_dir / "results.csv")
        emit(item, row=row)
    return write_study_report(out_dir, rows, cases, methods)


def write_study_report(out_dir, rows: list[StudyRow], cases, methods) -> Path:
    """``results.csv``, ``pareto.png`` and ``summary.md`` of finished study rows; returns the summary's path."""
    out_dir = Path(out_dir)
    _write_csv(rows, out_dir / "results.csv")
    _plot(rows, cases, methods, out_dir / "pareto.png")
    _write_atomic(out_dir / "summary.md", _markdown(rows, cases, methods).encode())
    return out_dir / "summary.md"


def run_study(spec: StudySpec, out_dir, progress: Callable[[StudyProgress], Any] | None = None,
              resume: bool = False) -> Path:
    """:func:`speed_vs_error` of a :class:`StudySpec`."""
    return speed_vs_error(out_dir, spec.case_list(), spec.methods, spec.channel_resolutions,
                          spec.cavity_resolutions, progress, spec.vortex_resolutions, resume)


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_bytes(data)
    os.replace(tmp, path)


CSV_COLUMNS = ("case", "method", "resolution", "particles", "steps", "wall_s", "max_error_pct", "rms_error_pct",
               "note")
"""The columns of ``results.csv``: a :class:`StudyRow` with its errors in % of the velocity scale, as in summary.md."""


def _csv_row(r: StudyRow) -> dict[str, Any]:
    return {"case": r.case, "method": r.method, "resolution": r.resolution, "particles": r.particles,
            "steps": r.steps, "wall_s": r.wall_s, "max_error_pct": 100 * r.max_error,
            "rms_error_pct": 100 * r.rms_error, "note": r.note}


def _read_csv(path: Path) -> list[StudyRow]:
    """The rows of a results.csv written by :func:`_write_csv` (none if there is no file)."""
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return [StudyRow(row["case"], row["method"], int(row["resolution"]), int(row["particles"]), int(row["steps"]),
                         float(row["wall_s"]), float(row["max_error_pct"]) / 100, float(row["rms_error_pct"]) / 100,
                         row["note"]) for row in csv.DictReader(fh)]


def _write_csv(rows: list[StudyRow], path: Path) -> None:
    tmp = path.with_name(f".{path.name}.part")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        writer.writerows(_csv_row(r) for r in rows)
    os.replace(tmp, path)


def _markdown(rows, cases, methods) -> str:
    lines = ["# Speed against error", "",
             f"Machine: {machine_description()}, Python {platform.python_version()}; "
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
        for method, marker in zip(methods, "oDs^"):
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
    tmp = path.with_name(f".{path.name}.part")
    fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    os.replace(tmp, path)
