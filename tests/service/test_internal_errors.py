"""An unhandled exception is a 500 problem+json that ends the request, not the connection.

Starlette's outermost error handler re-raises after answering, and uvicorn then resets the
keep-alive connection (issue 10: "after each [500] the keep-alive connection is reset").
``InternalErrors`` answers and returns; here the app raising must not reach the server.
"""

from __future__ import annotations

import asyncio

import httpx
from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.responses import StreamingResponse
from starlette.routing import Route

from service.middleware import InternalErrors


async def _boom(request):
    raise RuntimeError("a bug")


async def _late_boom(request):
    async def body():
        yield b"partial"
        raise RuntimeError("a bug after the response started")

    return StreamingResponse(body())


def _client() -> httpx.AsyncClient:
    # as in service.app: inside Starlette's ServerErrorMiddleware, which re-raises what reaches it
    app = Starlette(routes=[Route("/boom", _boom), Route("/late", _late_boom)], middleware=[Middleware(InternalErrors)])
    # raise_app_exceptions=True (the default): an exception escaping the app fails the request
    return httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://test")


def test_unhandled_exception_is_answered_and_not_reraised():
    async def go():
        async with _client() as c:
            r = await c.get("/boom")
            assert r.status_code == 500
            assert r.headers["content-type"] == "application/problem+json"
            assert r.json()["type"] == "/problems/internal-error" and "a bug" not in r.text

    asyncio.run(go())


def test_exception_after_the_response_started_is_reraised():
    async def go():
        async with _client() as c:
            try:
                await c.get("/late")
            except RuntimeError as exc:
                return str(exc)
            return None

    assert asyncio.run(go()) == "a bug after the response started"
