"""RFC 9457 problem details: every error the service returns is ``application/problem+json``.

A problem has ``type`` (a URI reference naming the kind of problem; documented under
``/problems/{slug}``), ``title``, ``status``, ``detail``, ``instance`` (the request path), and
for validation errors ``errors``: a list of ``{path, pointer, message, type}``.
"""

from __future__ import annotations

import json
from http import HTTPStatus
from typing import Any

from starlette.responses import Response

PROBLEM_JSON = "application/problem+json"

# slug -> (title, description) ; the description is served at /problems/{slug}
PROBLEM_TYPES: dict[str, tuple[str, str]] = {
    "malformed-json": ("Malformed JSON",
                       "The request body is not valid JSON (NaN and Infinity are not JSON and are rejected)."),
    "unsupported-media-type": ("Unsupported media type",
                               "Send the request body as application/json; every POST must be JSON (or carry an "
                               "Authorization header), so that no cross-site form can change anything."),
    "validation-error": ("Invalid request",
                         "One or more fields are invalid; `errors` lists each field's path and the reason."),
    "limit-exceeded": ("Case exceeds a service limit",
                       "The case asks for more particles, steps or output frames than this service allows, or "
                       "a study for more runs or particle-steps (or a run beyond the per-case limits); "
                       "`errors` says which limit (the FPMFLOW_MAX_* settings)."),
    "body-too-large": ("Request body too large", "The request body is larger than FPMFLOW_MAX_BODY_BYTES."),
    "not-found": ("Not found", "There is no such resource (or it belongs to another owner)."),
    "unauthorized": ("Authentication required",
                     "This service needs 'Authorization: Bearer <token>' with a token from its tokens file."),
    "host-not-allowed": ("Host not allowed",
                         "The Host header does not name this service (FPMFLOW_ALLOWED_HOSTS lists the names)."),
    "owner-queue-full": ("Too many queued jobs of one owner",
                         "One owner may have FPMFLOW_MAX_QUEUED_PER_OWNER jobs queued; retry when some have started."),
    "too-many-streams": ("Too many open event streams",
                         "Open event streams are limited per owner and in all; close one or poll the job."),
    "method-not-allowed": ("Method not allowed", "The resource does not support this HTTP method."),
    "job-state-conflict": ("Job is in the wrong state",
                           "The operation needs the job in another state (e.g. delete needs a finished job)."),
    "idempotency-key-reused": ("Idempotency-Key reused with a different body",
                               "An Idempotency-Key identifies one request body; send a new key for a new job."),
    "results-not-ready": ("Result not ready", "The artifact is not (yet) available for this job."),
    "queue-full": ("Too many queued jobs", "The queue is full (FPMFLOW_MAX_QUEUED); retry later."),
    "insufficient-storage": ("No space left on device",
                             "The disk of the service's data dir is too full: new jobs are refused below "
                             "FPMFLOW_MIN_FREE_BYTES free (`free_bytes` and `min_free_bytes` say how far), and an "
                             "operation that must write (the job store, a vtu.zip) found no room. Delete "
                             "finished jobs (DELETE /v1/jobs/{id} works on a full disk) and retry."),
    "bad-range": ("Bad Range header", "The Range header is malformed."),
    "range-not-satisfiable": ("Range not satisfiable", "The requested byte range lies outside the file."),
    "internal-error": ("Internal server error", "An unexpected error; the service log has the details."),
    "http-error": ("HTTP error", "A generic HTTP error."),
}


class ProblemError(Exception):
    """Raise anywhere in a request to answer with a problem+json response."""

    def __init__(self, status: int, slug: str, detail: str, *, errors: list[dict[str, Any]] | None = None,
                 headers: dict[str, str] | None = None, **extra: Any):
        super().__init__(detail)
        self.status = status
        self.slug = slug
        self.detail = detail
        self.errors = errors
        self.headers = headers or {}
        self.extra = extra


def problem_body(status: int, slug: str, detail: str | None, instance: str | None = None,
                 errors: list[dict[str, Any]] | None = None, **extra: Any) -> dict[str, Any]:
    title = PROBLEM_TYPES.get(slug, (None, None))[0]
    if title is None or slug == "http-error":
        try:
            title = HTTPStatus(status).phrase
        except ValueError:
            title = "Error"
    body: dict[str, Any] = {"type": f"/problems/{slug}", "title": title, "status": status}
    if detail:
        body["detail"] = detail
    if instance:
        body["instance"] = instance
    if errors is not None:
        body["errors"] = errors
    body.update(extra)
    return body


def problem_response(status: int, slug: str, detail: str | None, instance: str | None = None, *,
                     errors: list[dict[str, Any]] | None = None, headers: dict[str, str] | None = None,
                     **extra: Any) -> Response:
    body = problem_body(status, slug, detail, instance, errors, **extra)
    return Response(json.dumps(body, ensure_ascii=False, allow_nan=False, default=str),
                    status_code=status, media_type=PROBLEM_JSON, headers=headers)


def json_pointer(path: list[str | int]) -> str:
    return "#/" + "/".join(str(p).replace("~", "~0").replace("/", "~1") for p in path) if path else "#"


def dotted(path: list[str | int]) -> str:
    return ".".join(str(p) for p in path) if path else "(body)"


def field_error(path: list[str | int], message: str, type_: str) -> dict[str, Any]:
    return {"path": dotted(path), "pointer": json_pointer(path), "message": message, "type": type_}


_VARIANT_NAMES = {"constrained-float": "number", "float": "number", "constrained-int": "integer",
                  "int": "integer", "str": "string", "constrained-str": "string", "bool": "boolean"}


def pydantic_errors(errors: list[dict[str, Any]], document: Any, prefix: list[str | int] = ()) -> list[dict[str, Any]]:
    """Map pydantic error dicts to ``{path, pointer, message, type}`` with *real* JSON paths.

    Pydantic puts union branch labels (discriminator tags such as ``block``, or member names
    such as ``constrained-float``) into ``loc``; they are not keys of the document. Walk the
    submitted document along ``loc`` and keep only the steps that exist in it (a missing
    field's name, the last step of a ``missing`` error, is kept as well).
    """
    out = []
    for err in errors:
        loc = list(err.get("loc", ()))
        node = document
        path: list[str | int] = []
        variant = []
        for i, step in enumerate(loc):
            last = i == len(loc) - 1
            if isinstance(node, dict) and isinstance(step, str) and step in node:
                path.append(step)
                node = node[step]
            elif isinstance(node, list) and isinstance(step, int) and 0 <= step < len(node):
                path.append(step)
                node = node[step]
            elif last and err.get("type") in ("missing", "extra_forbidden") and isinstance(step, str):
                path.append(step)
            elif isinstance(node, dict) and step in node.values():
                continue  # a discriminator tag, e.g. the "block" of {"kind": "block", ...}
            else:
                variant.append(_VARIANT_NAMES.get(str(step), str(step)))
        msg = str(err.get("msg", "invalid"))
        if variant and err.get("type") not in ("missing",):
            # e.g. "as SoundSpeedEstimate: Input should be an object"
            msg = f"{msg} (as {'.'.join(variant)})"
        fe = field_error([*prefix, *path], msg, str(err.get("type", "value_error")))
        out.append(fe)
    # Drop exact duplicates, keep order.
    seen, unique = set(), []
    for e in out:
        key = (e["path"], e["message"])
        if key not in seen:
            seen.add(key)
            unique.append(e)
    return unique
