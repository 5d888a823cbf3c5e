"""A test-only job function (FPMFLOW_JOB_FUNCTION=tests.service.fake_jobs:dispatch).

Every run appends its out_dir's name (the job id) to ``<data dir>/runs.log`` before it
starts, so a test can count how often each job ran. A case named ``hang`` reports progress
once and then never again, like a solver kernel that does not return; every other case runs
the real solver.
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
