"""File downloads that a concurrent DELETE cannot break.

Starlette's FileResponse opens its path only when it starts sending; a DELETE in between made
the download a 500. Here the file is opened (without following symlinks) while the request is
checked, and the response reads that open file: its inode lives until the response is sent.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from starlette.background import BackgroundTask
from starlette.responses import FileResponse
from starlette.types import Receive, Scope, Send


def open_regular(path: Path) -> int | None:
    """A read-only descriptor of the regular file at ``path``; None if it is gone or not a regular file."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        return None
    return fd


_PROC_FD = Path("/proc/self/fd")


class OpenedFileResponse(FileResponse):
    """A FileResponse (Range requests and all) of an already open file descriptor, closed when sent."""

    def __init__(self, fd: int, path: Path, media_type: str, filename: str,
                 background: BackgroundTask | None = None):
        self._fd = fd
        # the descriptor's /proc entry reopens the same inode even once ``path`` is unlinked (Linux;
        # elsewhere the path itself, and the race stays)
        source = _PROC_FD / str(fd) if _PROC_FD.is_dir() else path
        super().__init__(source, media_type=media_type, filename=filename, background=background,
                         stat_result=os.fstat(fd))

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            os.close(self._fd)
