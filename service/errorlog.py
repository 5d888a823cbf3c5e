"""Logging for checks that run every fraction of a second: a failure that repeats is logged once
with its traceback, then once per ``every_s`` with a count, and once when it stops."""

from __future__ import annotations

import logging
import time


class RepeatedErrorLog:
    def __init__(self, logger: logging.Logger, every_s: float = 30.0):
        self.logger = logger
        self.every_s = every_s
        self._failing: dict[str, tuple[float, int]] = {}  # what -> (last logged, failures since)

    def failed(self, what: str, exc: BaseException) -> None:
        now = time.monotonic()
        if what not in self._failing:
            self.logger.error("%s failed", what, exc_info=exc)
            self._failing[what] = (now, 0)
            return
        logged, count = self._failing[what]
        if now - logged >= self.every_s:
            self.logger.error("%s still failing (%d more times in %.0f s): %s: %s", what, count + 1, now - logged,
                              type(exc).__name__, exc)
            self._failing[what] = (now, 0)
        else:
            self._failing[what] = (logged, count + 1)

    def ok(self, what: str) -> None:
        if self._failing.pop(what, None) is not None:
            self.logger.info("%s works again", what)
