"""A dependency-free progress bar for a job (one line, on stderr)."""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    seconds = max(0, int(round(seconds)))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressBar:
    """Redraws in place on a terminal; elsewhere prints a line every 10 % and on state changes."""

    def __init__(self, stream: TextIO | None = None, width: int = 30):
        self.stream = stream or sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_state: str | None = None
        self._last_decile = -1
        self._last_draw = 0.0
        self._open = False

    def line(self, job: Any) -> str:
        frac = min(1.0, max(0.0, float(job.progress or 0.0)))
        filled = int(round(frac * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        parts = [f"{job.id} [{bar}] {100 * frac:5.1f}%", job.state]  # the full id: what every command takes
        if job.n_steps:
            parts.append(f"step {job.step}/{job.n_steps}")
        if job.t_end:
            parts.append(f"t={job.t:.4g}/{job.t_end:.4g} s")
        if job.frames:
            parts.append(f"{job.frames} frames")
        if job.state == "running" and job.eta_s is not None:
            parts.append(f"eta {_duration(job.eta_s)}")
        return "  ".join(parts)

    def update(self, job: Any) -> None:
        text = self.line(job)
        if self.tty:
            now = time.monotonic()
            if job.state == self._last_state and now - self._last_draw < 0.1:
                return
            self._last_draw = now
            self.stream.write("\r\x1b[2K" + text)
            self._open = True
        else:
            decile = int(10 * min(1.0, max(0.0, float(job.progress or 0.0))))
            if job.state == self._last_state and decile == self._last_decile:
                return
            self._last_decile = decile
            self.stream.write(text + "\n")
        self._last_state = job.state
        self.stream.flush()

    def close(self, job: Any | None = None) -> None:
        if job is not None:
            self._last_state = None  # force the final line
            self.update(job)
        if self.tty and self._open:
            self.stream.write("\n")
            self.stream.flush()
        self._open = False
