"""Test-only job functions (FPMFLOW_JOB_FUNCTION=tests.service.fake_jobs:dispatch).

``dispatch``: every run appends its out_dir's name (the job id) to ``<data dir>/runs.log`` before it
starts, so a test can count how often each job ran. A case named ``hang`` reports progress
once and then never again, like a solver kernel that does not return; every other case runs
the real solver. ``instant_case`` / ``instant_study`` run no solver at all: they write
stand-in result files and end at once (the schema fuzzing of test_schema_fuzz.py).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from service.jobs import run_case


class _P:
    def __init__(self, **kw):
        self.__dict__.update(kw)


def dispatch(spec, out_dir: Path, progress) -> None:
    out_dir = Path(out_dir)
    log = out_dir.parent.parent / "runs.log"
    fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, f"{out_dir.name}\n".encode())
    finally:
        os.close(fd)
    if spec.name == "hang":
        progress(_P(step=0, n_steps=10, t=0.0, t_end=1.0, wall_s=0.0, eta_s=None, frames=0))
        while True:  # ignores cancellation: only the supervisor's kill ends this
            time.sleep(0.05)
    run_case(spec, out_dir, progress)


_VTU = ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian">\n'
        '<UnstructuredGrid><Piece NumberOfPoints="0" NumberOfCells="0"/></UnstructuredGrid>\n</VTKFile>\n')


def instant_case(spec, out_dir: Path, progress) -> None:
    """No solver (for the schema fuzzing): two complete VTU frames and a results.vtkhdf stand-in, at once."""
    frames = Path(out_dir) / "frames"
    frames.mkdir(parents=True, exist_ok=True)
    for k in range(2):
        (frames / f"{k}.vtu").write_text(_VTU)
    (Path(out_dir) / "results.vtkhdf").write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(1016))
    t_end = spec.time.t_end
    progress(_P(step=1, n_steps=1, t=t_end, t_end=t_end, wall_s=0.0, eta_s=0.0, frames=2))


def instant_study(spec, out_dir: Path, progress) -> None:
    """No solver: a study's three report files, at once."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.csv").write_text("case,method,resolution,max_error\npoiseuille,fpm,20,0.01\n")
    (out_dir / "summary.md").write_text("# Speed vs error (fake)\n")
    (out_dir / "pareto.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(56))
    progress(_P(step=1, n_steps=1, t=0.5, t_end=0.5, wall_s=0.0, eta_s=0.0, frames=0))
