"""Free space in the data dir: what a full disk looks like, and the ballast that lets the service
record it.

SQLite needs free pages to record anything, a job's failure and a DELETE included. So the web
process keeps a *ballast* file (``settings.reserve_bytes``) in the data dir; any process whose
store write meets a full disk deletes it and tries once more, and the web process puts it back
once the disk has twice its size free again. Running jobs stop, as failed "no space left on
device", when the jobs dir has less than ``reserve_bytes`` free; new jobs are refused (507) and
idle workers take none below ``settings.min_free_bytes``.
"""

from __future__ import annotations

import errno
import logging
import os
import shutil
import sqlite3
import threading
from pathlib import Path
from typing import Any

log = logging.getLogger("fpmflow.disk")

NO_SPACE = "no space left on device"
BALLAST_NAME = "ballast"
_FULL_ERRNOS = frozenset((errno.ENOSPC, errno.EDQUOT))
_SQLITE_FULL = 13
_FULL_TEXTS = ("no space left on device", "errno = 28", "disk quota exceeded", "database or disk is full")


def free_bytes(path: Path) -> int:
    """Bytes an unprivileged process can still write on the filesystem holding ``path``."""
    return shutil.disk_usage(path).free


def is_disk_full(exc: BaseException | None) -> bool:
    """Whether ``exc``, or an exception it was raised from or during, is a full disk (or quota):
    an OSError ENOSPC/EDQUOT, SQLite's SQLITE_FULL, or HDF5's RuntimeError quoting errno 28."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in _FULL_ERRNOS:
            return True
        if isinstance(exc, sqlite3.Error) and getattr(exc, "sqlite_errorcode", None) == _SQLITE_FULL:
            return True
        if any(text in str(exc).lower() for text in _FULL_TEXTS):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def mib(n: int) -> str:
    return f"{n / 2**20:.1f} MiB"


class Ballast:
    """A file of ``size`` allocated bytes that is given back to the disk when it is full."""

    def __init__(self, data_dir: Path, size: int):
        self.path = Path(data_dir) / BALLAST_NAME
        self.size = size
        self._warned = False

    def present(self) -> bool:
        try:
            return self.path.stat().st_size >= self.size > 0
        except OSError:
            return False

    def release(self) -> bool:
        """Delete the ballast; True if that freed space (so a failed write may be tried again)."""
        try:
            self.path.unlink()
        except FileNotFoundError:
            return False
        log.warning("the disk of %s is full: released the %s ballast so the job store can record what happens; "
                    "delete finished jobs to free space", self.path.parent, mib(self.size))
        return True

    def restore(self) -> bool:
        """Put the ballast (back) if it is missing and the disk has twice its size free."""
        if self.size <= 0 or self.present() or free_bytes(self.path.parent) < 2 * self.size:
            return False
        from fpm_core.output import allocate  # h5py with it: only where a ballast is made

        tmp = self.path.with_name(f".{BALLAST_NAME}.tmp")
        try:
            tmp.unlink(missing_ok=True)
            allocate(tmp, self.size)
            os.replace(tmp, self.path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            if not self._warned:  # tried every second: say it once
                log.warning("could not create the %s ballast %s: %s", mib(self.size), self.path, exc)
                self._warned = True
            return False
        self._warned = False
        return True


class DiskGuard:
    """The web process's view of the data dir's disk: the ballast, kept in place by a thread,
    and whether there is room for new jobs."""

    def __init__(self, data_dir: Path, min_free_bytes: int, reserve_bytes: int, interval_s: float = 1.0):
        self.data_dir = Path(data_dir)
        self.min_free_bytes = min_free_bytes
        self.ballast = Ballast(self.data_dir, reserve_bytes)
        self.interval_s = interval_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self.ballast.restore()
        self._thread = threading.Thread(target=self._tend, name="fpmflow-disk", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _tend(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                if self.ballast.restore():
                    log.info("space is back on the disk of %s: ballast restored", self.data_dir)
            except OSError as exc:  # e.g. the data dir vanished; keep tending
                log.warning("disk check of %s failed: %s", self.data_dir, exc)

    def free_bytes(self) -> int:
        return free_bytes(self.data_dir)

    def room_for_jobs(self) -> bool:
        return self.free_bytes() >= self.min_free_bytes

    def status(self) -> dict[str, Any]:
        usage = shutil.disk_usage(self.data_dir)
        return {"free_bytes": usage.free, "total_bytes": usage.total, "min_free_bytes": self.min_free_bytes,
                "reserve_bytes": self.ballast.size, "ballast": self.ballast.present(),
                "accepting_jobs": usage.free >= self.min_free_bytes}
