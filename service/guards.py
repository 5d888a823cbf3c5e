"""ASGI middleware that screens every HTTP request before a route sees it:

1. the Host header must name this service (DNS rebinding: a page served from elsewhere that
   resolves its own name to 127.0.0.1 sends its own name as Host);
2. with a tokens file, every route but the public ones needs ``Authorization: Bearer <token>``;
   the request's :class:`~service.auth.Principal` goes to ``request.state.principal``.
"""

from __future__ import annotations

from typing import Any

from .auth import OPEN, Tokens, bearer_token
from .problems import problem_response

PUBLIC_PATHS = ("/healthz", "/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json")
PUBLIC_PREFIXES = ("/problems/",)


def host_name(host_header: str) -> str:
    """``example.org:8000`` → ``example.org``; ``[::1]:8000`` → ``::1``."""
    host = host_header.strip().lower()
    if host.startswith("["):
        return host[1:].partition("]")[0]
    if host.count(":") == 1:
        return host.partition(":")[0]
    return host


def host_allowed(name: str, allowed: tuple[str, ...]) -> bool:
    for pattern in allowed:
        if pattern == "*" or name == pattern or (pattern.startswith("*.") and name.endswith(pattern[1:])):
            return True
    return False


class Guards:
    def __init__(self, app: Any, tokens: Tokens | None, allowed_hosts: tuple[str, ...]):
        self.app = app
        self.tokens = tokens
        self.allowed_hosts = allowed_hosts

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope.get("headers", ())}
        path = scope.get("path", "")
        problem = self._screen(path, headers, scope)
        if problem is not None:
            await problem(scope, receive, send)
            return
        await self.app(scope, receive, send)

    def _screen(self, path: str, headers: dict[str, str], scope: dict):
        host = host_name(headers.get("host", ""))
        if not host_allowed(host, self.allowed_hosts):
            return problem_response(400, "host-not-allowed",
                                    f"Host {host or '(none)'!r} is not one of this service's names; the operator "
                                    "adds names with FPMFLOW_ALLOWED_HOSTS", path, headers={"Connection": "close"})
        authorization = headers.get("authorization")
        public = path in PUBLIC_PATHS or path.startswith(PUBLIC_PREFIXES)
        if self.tokens is None:
            principal = OPEN
        else:
            token = bearer_token(authorization)
            principal = None if token is None else self.tokens.principal(token)
            if principal is None and not public:
                error = "" if authorization is None else ', error="invalid_token"'
                detail = ("this service needs 'Authorization: Bearer <token>'" if authorization is None
                          else "the bearer token is not valid")
                return problem_response(401, "unauthorized", detail, path,
                                        headers={"WWW-Authenticate": f'Bearer realm="fpmflow"{error}'})
        scope.setdefault("state", {})["principal"] = principal
        return None
