"""The FastAPI application: HTTP routes over the store, the executor and fpm_core.

``create_app(settings)`` builds it; :func:`service.serve` runs it under uvicorn. With
uvicorn directly: ``uvicorn --factory service.app:create_app`` (settings from FPMFLOW_*).
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import time
import uuid
from contextlib import asynccontextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Literal

from fastapi import FastAPI, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from starlette.background import BackgroundTask
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import FileResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Match

from . import __version__, artifacts, disk
from .downloads import OpenedFileResponse, open_regular
from .auth import Principal, Tokens
from .executor import Executor, executor_class
from .guards import Guards
from .locks import FileLock, LockBusy
from .middleware import BodyLimit, InternalErrors
from .models import ArtifactList, HealthView, JobPage, JobView, Problem
from .problems import PROBLEM_JSON, PROBLEM_TYPES, ProblemError, field_error, problem_response
from .settings import Settings, load_settings
from .store import (
    TERMINAL,
    IdempotencyMismatch,
    JobRecord,
    OwnerQueueFull,
    QueueFull,
    Store,
    StoreFull,
    UnknownCursor,
    WrongState,
)

log = logging.getLogger("fpmflow.service")


def _problem_doc(description: str) -> dict[str, Any]:
    return {"model": Problem, "content": {PROBLEM_JSON: {}}, "description": description}


_PROBLEM_RESPONSES: dict[int | str, dict[str, Any]] = {
    404: _problem_doc("No such job or artifact"), 422: _problem_doc("Invalid request")}


def _download_responses(media_type: str, not_ready: str | None = None) -> dict[int | str, dict[str, Any]]:
    """A file download: Range requests (206, or 400/416 for a bad Range), 409 while not ready."""
    docs: dict[int | str, dict[str, Any]] = {
        200: {"content": {media_type: {}}},
        206: {"description": "partial content (a Range request)",
              "content": {media_type: {}, "multipart/byteranges": {}}},
        400: _problem_doc("malformed Range header"), 416: _problem_doc("Range outside the file")}
    if not_ready is not None:
        docs[409] = _problem_doc(not_ready)
    return docs


_JOB_EXAMPLES = {
    "preset": {"summary": "a preset with parameters",
               "value": {"preset": "poiseuille", "params": {"resolution": 10, "t_end": 0.002}}},
    "study": {"summary": "a small speed-vs-error study",
              "value": {"study": {"cases": ["poiseuille"], "methods": ["fpm"], "channel_resolutions": [10]}}},
}
_FULL_DISK_RESPONSE: dict[int | str, dict[str, Any]] = {
    507: {"model": Problem, "content": {PROBLEM_JSON: {}},
          "description": "The data dir's disk is too full (problem type insufficient-storage)"}}

_RANGE_HEADER = {"parameters": [{"name": "Range", "in": "header", "required": False,
                                 "schema": {"type": "string"}, "description": "e.g. bytes=0-1023"}]}


def _iso(ts: float | None) -> str | None:
    if ts is None:
        return None
    return datetime.fromtimestamp(ts, timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def job_view(job: JobRecord, service_phase: str = "ready") -> dict[str, Any]:
    """The job as the API shows it; ``service_phase`` is the executor's (a queued job waits in
    ``compiling`` while no worker has compiled the solver yet)."""
    base = f"/v1/jobs/{job.id}"
    return {
        "id": job.id,
        "owner": job.owner,
        "name": job.name,
        "state": job.state,
        "phase": "compiling" if job.state == "queued" and service_phase == "compiling" else job.state,
        "progress": job.progress,
        "step": job.step,
        "n_steps": job.n_steps,
        "t": job.t,
        "t_end": job.t_end,
        "eta_s": job.eta_s if job.state == "running" else None,
        "frames": job.frames,
        "particles": job.particles,
        "created_at": _iso(job.created_at),
        "started_at": _iso(job.started_at),
        "finished_at": _iso(job.finished_at),
        "error": job.error,
        "cancel_requested": job.cancel_requested_at is not None,
        "attempts": job.attempts,
        "history": [{**h, "at": _iso(h["at"])} for h in job.history],
        "kind": job.kind,
        "source": job.source,
        "links": {"self": base, "events": f"{base}/events", "cancel": f"{base}/cancel",
                  "results": f"{base}/results", "spec": f"{base}/spec"},
    }


def is_json(content_type: str) -> bool:
    ctype = content_type.split(";")[0].strip().lower()
    return ctype == "application/json" or (ctype.startswith("application/") and ctype.endswith("+json"))


def _not_found(what: str) -> ProblemError:
    return ProblemError(404, "not-found", what)


def create_app(settings: Settings | None = None,
               executor_factory: Callable[[Settings, Store], Executor] | None = None) -> FastAPI:
    settings = settings or load_settings()
    tokens = Tokens.load(settings.tokens_file) if settings.tokens_file is not None else None
    guard = disk.DiskGuard(settings.data_dir, settings.min_free_bytes, settings.reserve_bytes)
    store = Store(settings.db_path, on_full=guard.ballast.release)
    streams: dict[str, int] = {}  # open event streams per owner
    executor_factory = executor_factory or executor_class(settings)
    state: dict[str, Any] = {}

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        for d in (settings.data_dir, settings.jobs_dir, settings.cache_dir):
            d.mkdir(parents=True, exist_ok=True)
        lock = FileLock(settings.data_dir / "service.lock")
        try:
            lock.acquire()
        except LockBusy:
            raise RuntimeError(f"another fpmflow service (pid {lock.holder_pid()}) is using {settings.data_dir}"
                               ) from None
        try:
            artifacts.empty_trash(settings.data_dir)
            guard.start()
            store.init()
            import fpm_core  # noqa: F401  (import once here, not during the first request)

            from .worker import import_function

            for env, path in (("FPMFLOW_JOB_FUNCTION", settings.job_function),
                              ("FPMFLOW_STUDY_FUNCTION", settings.study_function)):
                try:  # fail at start-up, not in every worker
                    import_function(path)
                except Exception as exc:
                    raise RuntimeError(f"{env}={path!r}: {exc}") from exc

            executor = executor_factory(settings, store)
            await run_in_threadpool(executor.start)
            state["executor"] = executor
            app.state.on_exit_signal = executor.begin_shutdown
            log.info("fpmflow service: data dir %s, %d worker(s), job function %s",
                     settings.data_dir, settings.workers, settings.job_function)
            yield
        finally:
            ex = state.pop("executor", None)
            if ex is not None:
                await run_in_threadpool(ex.shutdown)
            guard.stop()
            lock.release()

    app = FastAPI(
        title="fpmflow",
        version=__version__,
        summary="Run Finite Particle Method cases, follow them, download HDF5/VTU results.",
        lifespan=lifespan,
        responses=_PROBLEM_RESPONSES,
    )
    app.state.settings = settings
    app.state.store = store
    app.state.tokens = tokens
    app.state.server = None  # set by service.serve, to end event streams on shutdown

    def executor() -> Executor:
        return state["executor"]

    def view(job: JobRecord) -> dict[str, Any]:
        return job_view(job, executor().phase() if "executor" in state else "ready")

    # -- errors --------------------------------------------------------------------------
    @app.exception_handler(ProblemError)
    async def _problem(request: Request, exc: ProblemError) -> Response:
        return problem_response(exc.status, exc.slug, exc.detail, request.url.path, errors=exc.errors,
                                headers=exc.headers, **exc.extra)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> Response:
        if exc.status_code == 404:
            slug, detail = "not-found", f"no resource at {request.url.path}"
        elif exc.status_code == 405:
            slug, detail = "method-not-allowed", f"{request.method} is not allowed on {request.url.path}"
            # Starlette's Allow names the first route on the path only (GET of /v1/jobs/{id}, not DELETE)
            allowed = sorted({m for route in app.router.routes if route.matches(request.scope)[0] != Match.NONE
                              for m in getattr(route, "methods", None) or ()})
            return problem_response(405, slug, detail, request.url.path, headers={"Allow": ", ".join(allowed)})
        else:
            slug, detail = "http-error", str(exc.detail)
        return problem_response(exc.status_code, slug, detail, request.url.path, headers=getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> Response:
        errors = [field_error([str(p) for p in e.get("loc", ())], str(e.get("msg")), str(e.get("type")))
                  for e in exc.errors()]
        detail = "; ".join(f"{e['path']}: {e['message']}" for e in errors)
        return problem_response(422, "validation-error", detail, request.url.path, errors=errors)

    @app.exception_handler(StoreFull)
    async def _store_full(request: Request, exc: StoreFull) -> Response:
        return await _problem(request, _full_disk_problem("the job store cannot record this"))

    # -- helpers -------------------------------------------------------------------------
    def who(request: Request) -> Principal:
        return request.state.principal

    def _full_disk_problem(what: str) -> ProblemError:
        free = guard.free_bytes()
        return ProblemError(507, "insufficient-storage",
                            f"{what}: {disk.NO_SPACE} ({disk.mib(free)} free in the data dir; new jobs need "
                            f"{disk.mib(settings.min_free_bytes)}, FPMFLOW_MIN_FREE_BYTES); delete finished jobs "
                            "to free space", free_bytes=free, min_free_bytes=settings.min_free_bytes)

    def refuse_simple_post(request: Request) -> None:
        """A POST must be JSON or carry an Authorization header: a cross-site form can send only
        simple content types and no such header, so it cannot change anything here."""
        if not (is_json(request.headers.get("content-type", "")) or "authorization" in request.headers):
            raise ProblemError(415, "unsupported-media-type",
                               "a POST needs 'Content-Type: application/json' (with curl: --json '{}' where there is "
                               "nothing to send); form posts are refused")

    def get_job(job_id: str, request: Request) -> JobRecord:
        """The job, if this request's owner may see it (another owner's job does not exist for it)."""
        if not artifacts.JOB_ID.match(job_id):
            raise _not_found(f"no job {job_id!r}")
        job = store.get(job_id)
        if job is None or not who(request).may_see(job.owner):
            raise _not_found(f"no job {job_id!r}")
        return job

    def jdir(job: JobRecord) -> Path:
        return artifacts.job_dir(settings.jobs_dir, job.id)

    def not_a_case(job: JobRecord, name: str) -> None:
        """404 for a case artifact of a study job (which never has one)."""
        if job.kind == "study":
            raise _not_found(f"job {job.id} is a study; it has no {name} (its results: "
                             f"{', '.join(artifacts.STUDY_FILES)})")

    def case_frames(job: JobRecord, name: str) -> dict[int, artifacts.FileInfo]:
        """The complete VTU frames of a case job: 409 until a running job has written its first."""
        not_a_case(job, name)
        found = artifacts.frames(jdir(job))
        if found:
            return found
        if job.terminal or not json.loads(job.spec_json).get("output", {}).get("vtu", True):
            raise _not_found(f"job {job.id} has no VTU frames")
        raise ProblemError(409, "results-not-ready", f"job {job.id} is {job.state} and has written no frame yet; "
                           f"{name} is available once it has")

    # -- service -------------------------------------------------------------------------
    @app.get("/healthz", response_model=HealthView, tags=["service"],
             responses={503: {"model": HealthView, "description": "no worker alive"}},
             description="`status` is `degraded` when no worker is alive (503) or when the data dir has less "
                         "than `disk.min_free_bytes` free (200: the service serves results and deletes, but "
                         "refuses new jobs).")
    def healthz() -> Response:
        counts = store.counts()
        workers = executor().health() if "executor" in state else {}
        alive = not settings.workers or workers.get("alive", 0) > 0
        space = guard.status()
        ok = alive and space["accepting_jobs"]
        phase = executor().phase() if "executor" in state else "starting"
        body = {"status": "ok" if ok else "degraded", "phase": phase, "version": __version__, "jobs": counts,
                "workers": workers, "disk": space}
        return JSONResponse(body, status_code=200 if alive else 503)

    @app.get("/problems/{slug}", tags=["service"], include_in_schema=False)
    def problem_type(slug: str) -> dict[str, Any]:
        if slug not in PROBLEM_TYPES:
            raise _not_found(f"no problem type {slug!r}")
        title, description = PROBLEM_TYPES[slug]
        return {"type": f"/problems/{slug}", "title": title, "description": description}

    # -- presets -------------------------------------------------------------------------
    @app.get("/v1/presets", tags=["presets"])
    def list_presets() -> dict[str, Any]:
        import fpm_core

        names = list(fpm_core.preset_names())
        return {"items": [{"name": n, "href": f"/v1/presets/{n}"} for n in names]}

    @app.get("/v1/presets/{name}", tags=["presets"],
             description="The case a preset builds (with the paper's parameters). Query parameters are "
                         "passed to the preset, e.g. `?resolution=20&re=0.1`; submit the result as "
                         '`{"case": ...}` or submit `{"preset": name, "params": {...}}` directly.')
    def get_preset(name: str, request: Request) -> Response:
        import fpm_core

        if name not in fpm_core.preset_names():
            raise _not_found(f"no preset {name!r}; known: {', '.join(fpm_core.preset_names())}")
        from .cases import build_preset, parse_json

        params: dict[str, Any] = {}
        for key, value in request.query_params.items():
            try:  # ?re=0.1&method=sph: JSON values where they parse, else strings
                params[key] = parse_json(value.encode(), where=["query", key])
            except ProblemError as exc:
                if exc.status != 400:  # a number out of range: 422 naming it
                    raise
                params[key] = value
        spec = build_preset(name, params, ["query"])
        return Response(spec.model_dump_json(indent=2), media_type="application/json")

    # -- jobs ------------------------------------------------------------------------------
    @app.post("/v1/jobs", status_code=202, response_model=JobView, tags=["jobs"],
              openapi_extra={"requestBody": {"required": True, "content": {"application/json": {
                  "schema": {"$ref": "#/components/schemas/JobCreate"}, "examples": _JOB_EXAMPLES}}}},
              responses={400: _problem_doc("Malformed JSON, or a bad Idempotency-Key"),
                         413: _problem_doc("Body too large"), 415: _problem_doc("Not JSON"),
                         503: _problem_doc("Queue full (FPMFLOW_MAX_QUEUED); see Retry-After"),
                         **_FULL_DISK_RESPONSE},
              description="Submit a case (`{\"case\": CaseSpec}`) or a preset (`{\"preset\": name, \"params\": "
                          "{...}}`). Answers 202 with the queued job and `Location`. With an `Idempotency-Key` "
                          "header, the same key and body return the same job (never a second run).")
    async def create_job(request: Request) -> Response:
        from .cases import parse_json, resolve

        ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
        if not is_json(ctype):
            raise ProblemError(415, "unsupported-media-type",
                               f"send the body as JSON with 'Content-Type: application/json' (got {ctype or 'none'}; "
                               "with curl use --json or -H 'Content-Type: application/json')")
        key = request.headers.get("idempotency-key")
        if key is not None and not (1 <= len(key) <= 255 and key.isprintable() and key.isascii()):
            raise ProblemError(400, "validation-error", "Idempotency-Key must be 1-255 printable ASCII characters",
                               errors=[field_error(["headers", "Idempotency-Key"], "1-255 printable ASCII characters",
                                                   "value_error")])
        document = parse_json(await request.body())
        resolved = await run_in_threadpool(resolve, document, settings)
        if not await run_in_threadpool(guard.room_for_jobs):
            raise _full_disk_problem("the service takes no new jobs")
        job_id = uuid.uuid4().hex
        try:
            job, created = await run_in_threadpool(
                store.create, job_id=job_id, name=resolved.name, source=resolved.source,
                spec_json=resolved.spec.model_dump_json(), particles=resolved.particles, n_steps=resolved.steps,
                planned_frames=resolved.frames, t_end=resolved.t_end, kind=resolved.kind,
                idempotency_key=key, request_hash=resolved.request_hash, max_queued=settings.max_queued,
                max_queued_per_owner=settings.max_queued_per_owner, owner=who(request).owner)
        except IdempotencyMismatch as exc:
            raise ProblemError(422, "idempotency-key-reused",
                               f"Idempotency-Key {key!r} was used for job {exc.job_id} with a different body",
                               job_id=exc.job_id)
        except OwnerQueueFull:
            raise ProblemError(429, "owner-queue-full",
                               f"you have {settings.max_queued_per_owner} jobs queued, as many as one owner may "
                               "(FPMFLOW_MAX_QUEUED_PER_OWNER); retry when some have started",
                               headers={"Retry-After": "30"})
        except QueueFull:
            raise ProblemError(503, "queue-full", f"{settings.max_queued} jobs are already queued; retry later",
                               headers={"Retry-After": "30"})
        if created:
            executor().submit(job)
            log.info("job %s queued (%s, %d particles, %d %s)", job.id, job.name, resolved.particles,
                     resolved.steps, "runs" if resolved.kind == "study" else "steps")
        headers = {"Location": f"/v1/jobs/{job.id}"}
        if not created:
            headers["Idempotent-Replayed"] = "true"
        return JSONResponse(view(job), status_code=202, headers=headers)

    @app.get("/v1/jobs", response_model=JobPage, tags=["jobs"])
    def list_jobs(request: Request, limit: int = Query(20, ge=1, le=100, description="jobs per page"),
                  after: str | None = Query(None, pattern=r"^([0-9a-f]{32})?$",
                                            description="id of the last job of the previous page (empty: the "
                                                        "first page)"),
                  state_: Literal["queued", "running", "succeeded", "failed", "cancelled"] | None = Query(
                      None, alias="state", description="only jobs in this state")) -> Response:
        after = after or None
        try:
            principal = who(request)
            jobs, more = store.list(limit, after, state_, owner=None if principal.admin else principal.owner)
        except UnknownCursor:
            raise ProblemError(422, "validation-error", f"after: no job {after!r}",
                               errors=[field_error(["query", "after"], "no such job (deleted?)", "value_error")])
        def url(after_id: str | None) -> str:
            q = f"/v1/jobs?limit={limit}"
            if state_:
                q += f"&state={state_}"
            return q + (f"&after={after_id}" if after_id else "")
        nxt = url(jobs[-1].id) if more and jobs else None
        headers = {"Link": f'<{nxt}>; rel="next"'} if nxt else None
        return JSONResponse({"items": [view(j) for j in jobs], "next": nxt,
                             "links": {"self": url(after), "next": nxt}}, headers=headers)

    @app.get("/v1/jobs/{job_id}", response_model=JobView, tags=["jobs"])
    def get_job_route(job_id: str, request: Request) -> dict[str, Any]:
        job = get_job(job_id, request)
        return view(job)

    @app.get("/v1/jobs/{job_id}/spec", tags=["jobs"], description="The resolved case the job runs.")
    def get_spec(job_id: str, request: Request) -> Response:
        job = get_job(job_id, request)
        return Response(job.spec_json, media_type="application/json")

    @app.post("/v1/jobs/{job_id}/cancel", response_model=JobView, tags=["jobs"],
              responses={202: {"model": JobView, "description": "running: stops at its next step batch"},
                         409: _problem_doc("already ended"),
                         415: _problem_doc("not JSON and no Authorization header (no form posts)"),
                         **_FULL_DISK_RESPONSE},
              description="A queued job is cancelled at once (200); a running job stops at its next step "
                          "batch and keeps the frames written so far (202).")
    def cancel_job(job_id: str, request: Request) -> Response:
        refuse_simple_post(request)
        get_job(job_id, request)
        try:
            job, action = store.request_cancel(job_id)
        except WrongState as exc:
            raise ProblemError(409, "job-state-conflict", f"job {job_id} has already {exc.job.state}; nothing to "
                               "cancel", state=exc.job.state)
        if action == "requested":
            executor().cancel(job)
            log.info("job %s: cancel requested", job_id)
        return JSONResponse(view(job), status_code=202 if action == "requested" else 200)

    @app.delete("/v1/jobs/{job_id}", status_code=204, tags=["jobs"],
                responses={409: _problem_doc("not ended yet"), **_FULL_DISK_RESPONSE})
    def delete_job(job_id: str, request: Request) -> Response:
        job = get_job(job_id, request)
        if not job.terminal:
            raise ProblemError(409, "job-state-conflict",
                               f"job {job_id} is {job.state}; cancel it first and delete it once it has ended",
                               state=job.state)
        # Files first (an ended job never runs again): on a full disk, that frees the room the
        # store needs to delete the row.
        artifacts.remove_job_files(settings.data_dir, settings.jobs_dir, settings.cache_dir, job_id)
        store.delete(job_id)
        log.info("job %s deleted", job_id)
        return Response(status_code=204)

    @app.get("/v1/jobs/{job_id}/events", tags=["jobs"], response_class=StreamingResponse,
             responses={200: {"content": {"text/event-stream": {}}, "description": "event stream"}},
             description="Server-Sent Events: `progress` events (data: the job) whenever it changes, then one "
                         "`end` event when the job has ended; the stream then closes.")
    async def job_events(job_id: str, request: Request) -> Response:
        await run_in_threadpool(get_job, job_id, request)
        owner = who(request).owner
        if sum(streams.values()) >= settings.max_streams or streams.get(owner, 0) >= settings.max_streams_per_owner:
            raise ProblemError(429, "too-many-streams",
                               f"{streams.get(owner, 0)} of your event streams and {sum(streams.values())} in all are "
                               f"open; the limits are {settings.max_streams_per_owner} per owner and "
                               f"{settings.max_streams} in all (FPMFLOW_MAX_STREAMS_PER_OWNER, FPMFLOW_MAX_STREAMS); "
                               "close one, or poll GET /v1/jobs/{id}", headers={"Retry-After": "5"})
        poll = min(0.25, settings.progress_interval_s)

        def frame(event: str, seq: int, data: dict[str, Any]) -> str:
            return f"event: {event}\nid: {seq}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"

        async def stream():
            streams[owner] = streams.get(owner, 0) + 1
            try:
                yield "retry: 2000\n\n"
                async for chunk in updates():
                    yield chunk
            finally:
                streams[owner] -= 1
                if not streams[owner]:
                    del streams[owner]

        async def updates():
            last_key, seq, last_sent = None, 0, time.monotonic()
            while True:
                job = await run_in_threadpool(store.get, job_id)
                if job is None:
                    seq += 1
                    yield frame("end", seq, {"id": job_id, "state": "deleted"})
                    return
                key = (job.state, job.step, job.frames, job.updated_at)
                if key != last_key:
                    last_key = key
                    seq += 1
                    yield frame("progress", seq, view(job))
                    last_sent = time.monotonic()
                if job.state in TERMINAL:
                    seq += 1
                    yield frame("end", seq, view(job))
                    return
                server = app.state.server
                if server is not None and server.should_exit:
                    return
                if time.monotonic() - last_sent > 15:
                    yield ": keep-alive\n\n"
                    last_sent = time.monotonic()
                await asyncio.sleep(poll)

        # Start the stream here, so that it is counted now and uncounted however it ends (a started
        # async generator is closed by the event loop even if the response never iterates it).
        body = stream()
        opening = await body.__anext__()

        async def resumed():
            yield opening
            async for chunk in body:
                yield chunk

        return StreamingResponse(resumed(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})

    # -- results ---------------------------------------------------------------------------
    @app.get("/v1/jobs/{job_id}/results", response_model=ArtifactList, tags=["results"])
    def list_results(job_id: str, request: Request) -> dict[str, Any]:
        job = get_job(job_id, request)
        d = jdir(job)
        base = f"/v1/jobs/{job.id}/results"
        items: list[dict[str, Any]] = []
        if job.kind == "study":
            for name, info in artifacts.study_files(d).items():
                items.append({"name": name, "size": info.size, "media_type": artifacts.STUDY_FILES[name],
                              "href": f"{base}/{name}", "ready": job.terminal})
            return {"job_id": job.id, "state": job.state, "frames": 0, "artifacts": items}
        h5 = artifacts.hdf5_file(d)
        if h5 is not None:
            items.append({"name": artifacts.HDF5_NAME, "size": h5.size, "media_type": "application/x-hdf5",
                          "href": f"{base}/{artifacts.HDF5_NAME}", "ready": job.terminal})
        found = artifacts.frames(d)
        if found:
            times = artifacts.frame_times(d, found)
            for k, info in found.items():
                items.append({"name": f"frames/{k}.vtu", "size": info.size, "media_type": "application/xml",
                              "href": f"{base}/frames/{k}.vtu", "frame": k, "time": times.get(k), "ready": True})
            items.append({"name": artifacts.PVD_NAME, "size": None, "media_type": "application/xml",
                          "href": f"{base}/{artifacts.PVD_NAME}", "ready": True})
            cached = artifacts.regular_file(settings.cache_dir / job.id / artifacts.ZIP_NAME)
            items.append({"name": artifacts.ZIP_NAME, "size": cached.size if cached else None,
                          "media_type": "application/zip", "href": f"{base}/{artifacts.ZIP_NAME}", "ready": True})
        return {"job_id": job.id, "state": job.state, "frames": len(found), "artifacts": items}

    def _check_range(request: Request, size: int) -> None:
        """Answer bad Range headers with problem+json (Starlette would answer text/plain)."""
        value = request.headers.get("range")
        if value is None:
            return
        unit, _, spec = value.partition("=")
        if unit.strip().lower() != "bytes" or not spec.strip():
            raise ProblemError(400, "bad-range", f"malformed Range header {value!r}; use e.g. 'bytes=0-1023'")
        starts = []
        for part in spec.split(","):
            part = part.strip()
            if not part or "-" not in part:
                continue
            first, _, last = part.partition("-")
            first, last = first.strip(), last.strip()
            if (first and not first.isdigit()) or (last and not last.isdigit()) or not (first or last):
                continue
            if first and last and int(last) < int(first):
                raise ProblemError(400, "bad-range", f"malformed Range header {value!r}: end before start")
            starts.append(int(first) if first else max(0, size - int(last)))
        if not starts:
            raise ProblemError(400, "bad-range", f"malformed Range header {value!r}; use e.g. 'bytes=0-1023'")
        if any(not 0 <= s < size for s in starts):
            raise ProblemError(416, "range-not-satisfiable", f"the file has {size} bytes; {value!r} is outside it",
                               headers={"Content-Range": f"bytes */{size}"})

    def _file(request: Request, info: artifacts.FileInfo, media_type: str, filename: str,
              background: BackgroundTask | None = None) -> FileResponse:
        """The file opened now, so a DELETE from here on cannot break the download (service/downloads.py)."""
        fd = open_regular(info.path)
        if fd is None:
            raise _not_found(f"{info.path.name} is gone (the job was deleted?)")
        try:
            _check_range(request, os.fstat(fd).st_size)
            return OpenedFileResponse(fd, info.path, media_type, filename, background)
        except BaseException:
            os.close(fd)
            raise

    @app.get("/v1/jobs/{job_id}/results/results.vtkhdf", tags=["results"], response_class=FileResponse,
             responses=_download_responses("application/x-hdf5", "the job is still writing it"),
             openapi_extra=_RANGE_HEADER,
             description="The whole run as one VTKHDF (HDF5) file; Range requests supported.")
    def get_hdf5(job_id: str, request: Request) -> Response:
        job = get_job(job_id, request)
        not_a_case(job, artifacts.HDF5_NAME)
        info = artifacts.hdf5_file(jdir(job))
        if info is None:
            if not job.terminal:
                raise ProblemError(409, "results-not-ready", f"job {job_id} is {job.state}; results.vtkhdf "
                                   "is available when it has ended")
            raise _not_found(f"job {job_id} has no results.vtkhdf")
        if not job.terminal:
            raise ProblemError(409, "results-not-ready", f"job {job_id} is still writing results.vtkhdf; download "
                               "it when the job has ended (finished frames are at .../results/frames/{k}.vtu)")
        return _file(request, info, "application/x-hdf5", f"{job.name}-{job.id[:8]}.vtkhdf")

    @app.get("/v1/jobs/{job_id}/results/results.pvd", tags=["results"],
             responses={200: {"content": {"application/xml": {}}},
                        409: _problem_doc("the job has written no frame yet")},
             description="ParaView collection of the complete frames (their paths are frames/{k}.vtu). "
                         "Case jobs only (a study job has none: 404).")
    def get_pvd(job_id: str, request: Request) -> Response:
        job = get_job(job_id, request)
        d = jdir(job)
        found = case_frames(job, artifacts.PVD_NAME)
        return Response(artifacts.pvd_text(found, artifacts.frame_times(d, found)), media_type="application/xml",
                        headers={"Content-Disposition": 'attachment; filename="results.pvd"'})

    @app.get("/v1/jobs/{job_id}/results/frames/{name}", tags=["results"], response_class=FileResponse,
             responses=_download_responses("application/xml"),
             openapi_extra=_RANGE_HEADER,
             description="Frame `k` (counting from 0) as VTU, e.g. `.../frames/0.vtu`; Range requests supported.")
    def get_frame(job_id: str, name: str, request: Request) -> Response:
        job = get_job(job_id, request)
        m = artifacts.FRAME_FILE.match(name)
        if m is None or (len(m.group(1)) > 1 and m.group(1).startswith("0")):
            raise _not_found(f"no frame {name!r}; frames are named <k>.vtu with k = 0, 1, ...")
        k = int(m.group(1))
        info = artifacts.frames(jdir(job)).get(k)
        if info is None:
            raise _not_found(f"job {job_id} has no frame {k}")
        return _file(request, info, "application/xml", f"{job.name}-{job.id[:8]}-{k}.vtu")

    @app.get("/v1/jobs/{job_id}/results/vtu.zip", tags=["results"], response_class=FileResponse,
             responses={**_download_responses("application/zip", "the job has written no frame yet"),
                        **_FULL_DISK_RESPONSE},
             openapi_extra=_RANGE_HEADER,
             description="`results.pvd` and `frames/*.vtu`: unzip and open results.pvd in ParaView (a time "
                         "series). For a job still running it holds the frames written so far. Case jobs only "
                         "(a study job has none: 404).")
    async def get_zip(job_id: str, request: Request) -> Response:
        job = await run_in_threadpool(get_job, job_id, request)
        d = jdir(job)
        await run_in_threadpool(case_frames, job, artifacts.ZIP_NAME)
        filename = f"{job.name}-{job.id[:8]}-vtu.zip"

        if job.terminal:
            return _file(request, await terminal_zip(job), "application/zip", filename)
        tmp = settings.cache_dir / "tmp" / f"{job.id}-{uuid.uuid4().hex[:8]}.zip"
        try:
            await run_in_threadpool(artifacts.build_zip, d, tmp)
        except OSError as exc:
            if disk.is_disk_full(exc):
                raise zip_full_disk(job) from None
            raise
        return _file(request, artifacts.regular_file(tmp), "application/zip", filename,
                     background=BackgroundTask(tmp.unlink, missing_ok=True))

    def zip_full_disk(job: JobRecord) -> ProblemError:
        return _full_disk_problem(f"no room to build vtu.zip (the frames are at /v1/jobs/{job.id}/results/frames/"
                                  "{k}.vtu)")

    async def terminal_zip(job: JobRecord) -> artifacts.FileInfo:
        """The cached vtu.zip of an ended job, built on first request; 404 if a DELETE comes
        meanwhile (it moves the frames away mid-build, or removes the cache before the zip lands)."""
        dest = settings.cache_dir / job.id / artifacts.ZIP_NAME
        info = artifacts.regular_file(dest)
        if info is not None:
            return info
        try:
            await run_in_threadpool(artifacts.build_zip, jdir(job), dest)
        except OSError as exc:
            if disk.is_disk_full(exc):
                raise zip_full_disk(job) from None
            if await run_in_threadpool(store.get, job.id) is not None:
                raise
        info = artifacts.regular_file(dest)
        if info is None or await run_in_threadpool(store.get, job.id) is None:
            await run_in_threadpool(artifacts.remove_job_files, settings.data_dir, settings.jobs_dir,
                                    settings.cache_dir, job.id)
            raise _not_found(f"job {job.id} was deleted")
        return info

    def study_file_route(name: str, media_type: str) -> None:
        """``GET /v1/jobs/{id}/results/<name>`` for one report file of a study job (one route per
        name, no path parameter: nothing else under results/ can reach this handler)."""

        @app.get(f"/v1/jobs/{{job_id}}/results/{name}", tags=["results"], response_class=FileResponse,
                 name=f"get_study_{name.replace('.', '_')}",
                 responses=_download_responses(media_type.split(";")[0], "the study is still running"),
                 openapi_extra=_RANGE_HEADER,
                 description=f"A study job's `{name}`, once the job has ended (a stopped study has the "
                             "results.csv of its finished runs). Range supported.")
        def get_study_file(job_id: str, request: Request) -> Response:
            job = get_job(job_id, request)
            if job.kind != "study":
                raise _not_found(f"job {job_id} is not a study; it has no {name}")
            if not job.terminal:
                raise ProblemError(409, "results-not-ready", f"job {job_id} is {job.state}; {name} is available "
                                   "when the study has ended")
            info = artifacts.study_file(jdir(job), name)
            if info is None:
                raise _not_found(f"job {job_id} has no {name}" + (" (the study did not finish)"
                                                                  if job.state != "succeeded" else ""))
            stem, _, ext = name.rpartition(".")
            return _file(request, info, media_type, f"{job.name}-{job.id[:8]}-{stem}.{ext}")

    for _name, _media_type in artifacts.STUDY_FILES.items():
        study_file_route(_name, _media_type)

    # -- OpenAPI: document the request body we parse by hand -----------------------------------
    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        from .cases import JobCreate

        schema = get_openapi(title=app.title, version=app.version, summary=app.summary, routes=app.routes,
                             description="Errors are RFC 9457 `application/problem+json`.")
        body = JobCreate.model_json_schema(ref_template="#/components/schemas/{model}")
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        comps.update(body.pop("$defs", {}))
        comps["JobCreate"] = body
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
    app.add_middleware(InternalErrors)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(Guards, tokens=tokens, allowed_hosts=settings.hosts)  # outermost: before any body is read
    return app
