"""The job function a worker runs by default: the real solver.

A job function is any callable ``f(spec, out_dir, progress) -> None`` named by the
``FPMFLOW_JOB_FUNCTION`` setting (``"module:function"``). ``progress`` must be called with
an object that has the attributes of :class:`fpm_core.Progress` (``step, n_steps, t, t_end,
wall_s, eta_s, frames``); when it raises, the function must stop and let the exception out.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable


def run_case(spec: Any, out_dir: Path, progress: Callable[[Any], None]) -> None:
    import fpm_core

    fpm_core.run(spec, out_dir, progress=progress)
