"""The job functions a worker runs by default: the real solver, and the speed-vs-error study.

A job function is any callable ``f(spec, out_dir, progress) -> None`` named by the
``FPMFLOW_JOB_FUNCTION`` setting (``"module:function"``). ``progress`` must be called with
an object that has the attributes of :class:`fpm_core.Progress` (``step, n_steps, t, t_end,
wall_s, eta_s, frames``); when it raises, the function must stop and let the exception out.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable


def run_case(spec: Any, out_dir: Path, progress: Callable[[Any], None]) -> None:
    """The solver; a job started again (its worker was lost) continues from its checkpoint."""
    import fpm_core

    fpm_core.run(spec, out_dir, progress=progress, resume=True)


class _StudyProgress:
    """A study's progress in the shape the worker's Reporter reads (``fpm_core.Progress``'s
    attributes), plus ``where`` and ``kept`` for its stop messages: ``step``/``n_steps`` are
    runs done / runs in the study, ``t``/``t_end`` the simulated time of the run in progress."""

    frames = 0

    def __init__(self, p: Any):
        self.step, self.n_steps = p.runs_done, p.runs_total
        self.t, self.t_end = p.t, p.t_end
        self.wall_s, self.eta_s = p.wall_s, p.eta_s
        current = "" if p.row is not None else f", in run {p.runs_done + 1} ({p.label})"
        self.where = f"after {p.runs_done} of {p.runs_total} runs{current}"
        self.kept = (f"results.csv holds the {p.runs_done} finished run{'s' if p.runs_done != 1 else ''}"
                     if p.runs_done else "no run had finished")


def run_study(spec: Any, out_dir: Path, progress: Callable[[Any], None]) -> None:
    """The study job function: ``fpm_core.report.run_study`` into the job's directory; a study
    started again (its worker was lost) keeps the runs it had finished."""
    from fpm_core.report import run_study as run

    run(spec, out_dir, progress=lambda p: progress(_StudyProgress(p)), resume=True)
