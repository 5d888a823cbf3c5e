"""Typed exceptions, built from the service's RFC 9457 ``application/problem+json`` answers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


class FpmflowError(Exception):
    """Base class of every error this client raises."""


class ConnectionFailed(FpmflowError):
    """The service could not be reached (or the connection broke) after the retries."""


@dataclass(frozen=True)
class FieldError:
    path: str
    message: str
    type: str = ""
    pointer: str = ""

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


class ApiError(FpmflowError):
    """The service answered with an error status (4xx/5xx)."""

    def __init__(self, status: int, problem: dict[str, Any], *, method: str = "", url: str = ""):
        self.status = status
        self.problem = problem
        self.type: str = str(problem.get("type", "about:blank"))
        self.title: str = str(problem.get("title", ""))
        self.detail: str = str(problem.get("detail", ""))
        self.instance: str | None = problem.get("instance")
        self.errors: list[FieldError] = [
            FieldError(str(e.get("path", "")), str(e.get("message", "")), str(e.get("type", "")),
                       str(e.get("pointer", "")))
            for e in problem.get("errors") or [] if isinstance(e, dict)]
        self.method, self.url = method, url
        super().__init__(self._text())

    @property
    def slug(self) -> str:
        """The last part of ``type``, e.g. ``validation-error``."""
        return self.type.rstrip("/").rsplit("/", 1)[-1]

    def _text(self) -> str:
        head = f"{self.status} {self.title}".strip()
        if self.detail and not self.errors:
            head += f": {self.detail}"
        lines = [head] + [f"  {e}" for e in self.errors]
        return "\n".join(lines)


class BadRequest(ApiError):
    """400: e.g. malformed JSON."""


class NotFound(ApiError):
    """404: no such job, artifact or preset."""


class Conflict(ApiError):
    """409: the job is in the wrong state (e.g. cancel a finished job, delete a running one)."""


class PayloadTooLarge(ApiError):
    """413: the request body is over the service's limit."""


class UnsupportedMediaType(ApiError):
    """415."""


class ValidationFailed(ApiError):
    """422: the case or the request is invalid; ``errors`` lists each bad field's path and why."""


class LimitExceeded(ValidationFailed):
    """422: the case asks for more particles, steps or frames than the service allows."""


class IdempotencyKeyReused(ValidationFailed):
    """422: the Idempotency-Key was used before with another body."""


class ServiceUnavailable(ApiError):
    """503: e.g. the queue is full; retry later."""


class ServerError(ApiError):
    """5xx."""


class JobFailed(FpmflowError):
    """Raised by ``Client.wait(..., check=True)`` when the job did not succeed."""

    def __init__(self, job: Any):
        self.job = job
        super().__init__(f"job {job.id} {job.state}" + (f": {job.error}" if job.error else ""))


class JobCancelled(JobFailed):
    pass


class JobNotFinished(FpmflowError):
    """``Client.download`` of a job that has not ended, without ``partial=True``."""

    def __init__(self, job: Any):
        self.job = job
        super().__init__(f"job {job.id} is {job.state}; wait for it first (or pass partial=True)")


class WaitTimeout(FpmflowError):
    def __init__(self, job: Any, timeout: float):
        self.job = job
        super().__init__(f"job {job.id} still {job.state} after {timeout:g} s")


_BY_STATUS: dict[int, type[ApiError]] = {
    400: BadRequest, 404: NotFound, 409: Conflict, 413: PayloadTooLarge, 415: UnsupportedMediaType,
    422: ValidationFailed, 503: ServiceUnavailable,
}
_BY_SLUG: dict[str, type[ApiError]] = {
    "limit-exceeded": LimitExceeded, "idempotency-key-reused": IdempotencyKeyReused,
}


def error_from_response(response: Any) -> ApiError:
    """An :class:`ApiError` subclass for an httpx error response (problem+json or not)."""
    try:
        problem = response.json()
        if not isinstance(problem, dict):
            raise ValueError
    except ValueError:
        problem = {"title": getattr(response, "reason_phrase", "") or "error",
                   "detail": response.text[:500] if hasattr(response, "text") else ""}
    status = response.status_code
    slug = str(problem.get("type", "")).rstrip("/").rsplit("/", 1)[-1]
    cls = _BY_SLUG.get(slug) or _BY_STATUS.get(status) or (ServerError if status >= 500 else ApiError)
    request = getattr(response, "request", None)
    return cls(status, problem, method=getattr(request, "method", ""), url=str(getattr(request, "url", "")))
