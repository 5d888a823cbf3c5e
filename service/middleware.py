"""ASGI middleware: cap request bodies before anything parses them; answer unhandled errors."""

from __future__ import annotations

import logging
from typing import Any

from .problems import problem_response

log = logging.getLogger("fpmflow.service")

_DRAIN_LIMIT = 64 * 1024 * 1024  # read and discard up to this much of an oversized body


class BodyLimit:
    """Buffer each HTTP request body up to ``max_bytes``; answer 413 problem+json beyond.

    A too-large ``Content-Length`` is refused without buffering anything; the body is
    drained (up to 64 MiB) so that the client, still sending, reads the 413 rather than a
    reset connection.
    """

    def __init__(self, app: Any, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = None
        expects_continue = False
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = None
            elif name == b"expect" and value.lower() == b"100-continue":
                expects_continue = True
        too_large = declared is not None and declared > self.max_bytes
        chunks: list[bytes] = []
        total = 0
        disconnected = False
        while not too_large:
            message = await receive()
            if message["type"] == "http.disconnect":
                disconnected = True
                break
            body = message.get("body", b"")
            total += len(body)
            if total > self.max_bytes:
                too_large = True
                break
            chunks.append(body)
            if not message.get("more_body", False):
                break
        if too_large:
            if not expects_continue:  # a client waiting for "100 Continue" has sent nothing yet
                await self._drain(receive, total)
            size = f"{declared} bytes" if declared is not None else f"more than {self.max_bytes} bytes"
            response = problem_response(413, "body-too-large",
                                        f"the request body ({size}) exceeds the limit of {self.max_bytes} bytes",
                                        scope.get("path"), headers={"Connection": "close"})
            await response(scope, receive, send)
            return
        if disconnected:
            return

        replay = [{"type": "http.request", "body": b"".join(chunks), "more_body": False}]

        async def replay_receive() -> dict:
            if replay:
                return replay.pop()
            return await receive()

        await self.app(scope, replay_receive, send)

    async def _drain(self, receive: Any, seen: int) -> None:
        while seen < _DRAIN_LIMIT:
            message = await receive()
            if message["type"] != "http.request":
                return
            seen += len(message.get("body", b""))
            if not message.get("more_body", False):
                return


class InternalErrors:
    """Answer an unhandled exception with a 500 problem+json and keep the connection open.

    Starlette's outermost handler re-raises after answering, and uvicorn then resets the
    client's keep-alive connection; this one answers and returns. An exception after the
    response has started cannot be answered and is re-raised.
    """

    def __init__(self, app: Any):
        self.app = app

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracking_send(message: dict) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception:
            if started:
                raise
            log.exception("unhandled error on %s %s", scope.get("method"), scope.get("path"))
            response = problem_response(500, "internal-error", "unexpected error; see the service log", scope.get("path"))
            await response(scope, receive, send)
