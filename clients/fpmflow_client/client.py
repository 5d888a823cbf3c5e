"""The Python client of the fpmflow job service (HTTP only, on httpx)."""

from __future__ import annotations

import json
import os
import time
import uuid
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path, PurePosixPath
from typing import Any, Iterator, Mapping

import httpx

from .errors import (ConnectionFailed, FpmflowError, JobCancelled, JobFailed, JobNotFinished, NotFound, WaitTimeout,
                     error_from_response)
from .progress import ProgressBar

DEFAULT_URL = "http://127.0.0.1:8000"
TERMINAL = frozenset({"succeeded", "failed", "cancelled"})
STUDY_FILES = ("summary.md", "results.csv", "pareto.png")
"""What a study job produces (``GET /v1/jobs/{id}/results/{name}``)."""


@dataclass(frozen=True)
class Job:
    """A job as the service reports it (``raw`` has every field, including newer ones)."""

    id: str
    state: str
    progress: float = 0.0
    name: str = ""
    step: int = 0
    n_steps: int | None = None
    t: float = 0.0
    t_end: float | None = None
    eta_s: float | None = None
    frames: int = 0
    particles: int | None = None
    created_at: str | None = None
    started_at: str | None = None
    finished_at: str | None = None
    error: str | None = None
    cancel_requested: bool = False
    attempts: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    kind: str = "case"
    source: dict[str, Any] = field(default_factory=dict)
    links: dict[str, str] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> "Job":
        names = {f.name for f in fields(cls)} - {"raw"}
        return cls(**{k: v for k, v in data.items() if k in names}, raw=dict(data))

    @property
    def done(self) -> bool:
        return self.state in TERMINAL

    @property
    def succeeded(self) -> bool:
        return self.state == "succeeded"


@dataclass(frozen=True)
class Artifact:
    name: str
    href: str
    size: int | None = None
    media_type: str = ""
    ready: bool = True
    frame: int | None = None
    time: float | None = None

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> "Artifact":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


@dataclass(frozen=True)
class JobPage:
    items: list[Job]
    next: str | None

    @property
    def next_after(self) -> str | None:
        return self.items[-1].id if self.next and self.items else None


def _request_body(case_or_preset: Any, params: Mapping[str, Any] | None) -> dict[str, Any]:
    """A preset name, a path to a JSON file, a dict (a CaseSpec or a full request body), or
    an object with ``model_dump`` (e.g. a ``fpm_core.CaseSpec``, duck-typed)."""
    obj = case_or_preset
    if isinstance(obj, (str, os.PathLike)):
        text = os.fspath(obj)
        if isinstance(obj, os.PathLike) or text.endswith(".json") or os.path.sep in text or os.path.isfile(text):
            with open(text, encoding="utf-8") as f:
                obj = json.load(f)
        else:
            return {"preset": text, "params": dict(params)} if params else {"preset": text}
    if hasattr(obj, "model_dump") and callable(obj.model_dump):
        obj = obj.model_dump(mode="json")
    if not isinstance(obj, Mapping):
        raise TypeError(f"submit() takes a preset name, a JSON file, a dict or a CaseSpec, not {type(obj).__name__}")
    body = dict(obj)
    if not ({"case", "preset", "study"} & body.keys() and body.keys() <= {"case", "preset", "params", "study"}):
        body = {"case": body}  # a bare CaseSpec
    if params:
        if "preset" not in body:
            raise TypeError("params go with a preset")
        body["params"] = {**(body.get("params") or {}), **params}
    return body


def _safe_member(dest: Path, name: str) -> Path:
    p = PurePosixPath(name)
    if not name or p.is_absolute() or ".." in p.parts or "\\" in name or ":" in name:
        raise FpmflowError(f"refusing to extract {name!r} (unsafe path in the archive)")
    target = (dest / Path(*p.parts)).resolve()
    if dest.resolve() not in target.parents:
        raise FpmflowError(f"refusing to extract {name!r} (outside {dest})")
    return target


class Client:
    """``Client("http://127.0.0.1:8000", token=...)``; the URL defaults to ``$FPMFLOW_URL``, the
    bearer token (for a service started with a tokens file) to ``$FPMFLOW_TOKEN``.

    Safe to retry: GETs are retried on connection errors, and :meth:`submit` sends an
    ``Idempotency-Key`` (a new one per call unless given), so a retried submission never
    starts a second run.
    """

    def __init__(self, base_url: str | None = None, *, token: str | None = None, timeout: float = 30.0,
                 retries: int = 3, headers: Mapping[str, str] | None = None,
                 transport: httpx.BaseTransport | None = None):
        self.base_url = (base_url or os.environ.get("FPMFLOW_URL") or DEFAULT_URL).rstrip("/")
        self.retries = retries
        token = token or os.environ.get("FPMFLOW_TOKEN")
        auth = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=self.base_url, timeout=timeout, headers={**auth, **(headers or {})},
                                  transport=transport, follow_redirects=False)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- plumbing --------------------------------------------------------------------------
    def _request(self, method: str, path: str, *, retry: bool = True, **kw: Any) -> httpx.Response:
        attempts = self.retries + 1 if retry else 1
        for attempt in range(attempts):
            try:
                r = self._http.request(method, path, **kw)
            except httpx.TransportError as exc:
                if attempt + 1 >= attempts:
                    raise ConnectionFailed(f"{method} {self.base_url}{path}: {exc}") from exc
                time.sleep(min(2.0, 0.2 * 2**attempt))
                continue
            if r.status_code >= 400:
                raise error_from_response(r)
            return r
        raise AssertionError("unreachable")

    # -- service ---------------------------------------------------------------------------
    def health(self) -> dict[str, Any]:
        return self._request("GET", "/healthz").json()

    def presets(self) -> list[str]:
        return [p["name"] for p in self._request("GET", "/v1/presets").json()["items"]]

    def preset(self, name: str, **params: Any) -> dict[str, Any]:
        """The case a preset builds (optionally with parameters), as a dict."""
        q = {k: json.dumps(v) if not isinstance(v, str) else v for k, v in params.items()}
        return self._request("GET", f"/v1/presets/{name}", params=q).json()

    # -- jobs ------------------------------------------------------------------------------
    def submit(self, case_or_preset: Any, params: Mapping[str, Any] | None = None, *,
               idempotency_key: str | None = None) -> Job:
        """Queue a job: ``submit("poiseuille", {"re": 0.1})``, ``submit("case.json")``,
        ``submit({"preset": ...})``, ``submit(case_dict)`` or ``submit(case_spec)``."""
        body = _request_body(case_or_preset, params)
        key = idempotency_key or uuid.uuid4().hex
        r = self._request("POST", "/v1/jobs", json=body, headers={"Idempotency-Key": key})
        return Job.from_json(r.json())

    def submit_study(self, study: Mapping[str, Any] | None = None, *, idempotency_key: str | None = None,
                     **fields: Any) -> Job:
        """Queue a speed-vs-error study job: ``submit_study({"cases": ["poiseuille"], "methods":
        ["fpm", "sph"], "channel_resolutions": [10, 20]})`` or the same as keywords; fields left
        out take the service's defaults (the full study). Its results are ``summary.md``,
        ``results.csv`` and ``pareto.png`` (:meth:`download`)."""
        body = {"study": {**dict(study or {}), **fields}}
        key = idempotency_key or uuid.uuid4().hex
        r = self._request("POST", "/v1/jobs", json=body, headers={"Idempotency-Key": key})
        return Job.from_json(r.json())

    def get(self, job_id: str) -> Job:
        return Job.from_json(self._request("GET", f"/v1/jobs/{job_id}").json())

    def list(self, limit: int = 20, after: str | None = None, state: str | None = None) -> JobPage:
        params: dict[str, Any] = {"limit": limit}
        if after:
            params["after"] = after
        if state:
            params["state"] = state
        data = self._request("GET", "/v1/jobs", params=params).json()
        return JobPage([Job.from_json(j) for j in data["items"]], data.get("next"))

    def iter_jobs(self, state: str | None = None, page_size: int = 100) -> Iterator[Job]:
        """Every job, newest first, page by page."""
        after = None
        while True:
            page = self.list(page_size, after, state)
            yield from page.items
            after = page.next_after
            if after is None:
                return

    def cancel(self, job_id: str) -> Job:
        """Cancel: a queued job at once; a running one at its next step batch (frames kept)."""
        return Job.from_json(self._request("POST", f"/v1/jobs/{job_id}/cancel", json={}).json())

    def delete(self, job_id: str) -> None:
        """Remove a finished job and its files."""
        self._request("DELETE", f"/v1/jobs/{job_id}", retry=False)

    def spec(self, job_id: str) -> dict[str, Any]:
        return self._request("GET", f"/v1/jobs/{job_id}/spec").json()

    def results(self, job_id: str) -> list[Artifact]:
        data = self._request("GET", f"/v1/jobs/{job_id}/results").json()
        return [Artifact.from_json(a) for a in data["artifacts"]]

    # -- following a job -------------------------------------------------------------------
    def events(self, job_id: str, read_timeout: float = 60.0) -> Iterator[tuple[str, dict[str, Any]]]:
        """Server-Sent Events of a job: ``("progress", job_dict)`` ... ``("end", job_dict)``."""
        timeout = httpx.Timeout(10.0, read=read_timeout)
        try:
            with self._http.stream("GET", f"/v1/jobs/{job_id}/events", timeout=timeout,
                                   headers={"Accept": "text/event-stream"}) as r:
                if r.status_code >= 400:
                    r.read()
                    raise error_from_response(r)
                event, data = "message", []
                for line in r.iter_lines():
                    if line == "":
                        if data:
                            yield event, json.loads("\n".join(data))
                        event, data = "message", []
                    elif line.startswith(":"):
                        continue
                    else:
                        name, _, value = line.partition(":")
                        value = value[1:] if value.startswith(" ") else value
                        if name == "event":
                            event = value
                        elif name == "data":
                            data.append(value)
        except httpx.TransportError as exc:
            raise ConnectionFailed(f"event stream of job {job_id}: {exc}") from exc

    def wait(self, job_id: str, progress: bool = False, timeout: float | None = None, *,
             check: bool = False, poll_interval: float = 0.5) -> Job:
        """Block until the job has ended; return it. ``progress=True`` draws a progress bar
        on stderr. ``check=True`` raises :class:`JobFailed` / :class:`JobCancelled` unless it
        succeeded. Follows the event stream, reconnecting (or polling) if it breaks."""
        deadline = None if timeout is None else time.monotonic() + timeout
        bar = ProgressBar() if progress else None
        job = self.get(job_id)
        failures = 0
        try:
            while not job.done:
                if deadline is not None and time.monotonic() >= deadline:
                    raise WaitTimeout(job, timeout)  # type: ignore[arg-type]
                if bar:
                    bar.update(job)
                remaining = 60.0 if deadline is None else max(0.5, min(60.0, deadline - time.monotonic()))
                try:
                    for event, data in self.events(job_id, read_timeout=remaining + 1):
                        if data.get("state") == "deleted":
                            raise NotFound(404, {"title": "Not Found", "detail": f"job {job_id} was deleted"})
                        job = Job.from_json(data)
                        failures = 0
                        if bar:
                            bar.update(job)
                        if event == "end" or job.done:
                            break
                        if deadline is not None and time.monotonic() >= deadline:
                            break
                except ConnectionFailed:
                    failures += 1
                    if failures > self.retries + 3:
                        raise
                    time.sleep(poll_interval)
                    job = self.get(job_id)
        finally:
            if bar:
                bar.close(job)
        if check and not job.succeeded:
            raise (JobCancelled if job.state == "cancelled" else JobFailed)(job)
        return job

    # -- downloads -------------------------------------------------------------------------
    def download_file(self, job_id: str, name: str, target: str | os.PathLike[str]) -> Path:
        """Stream one artifact (``results.vtkhdf``, ``frames/3.vtu``, ``vtu.zip``...) to
        ``target``; an interrupted download resumes with a Range request."""
        target = Path(target)
        target.parent.mkdir(parents=True, exist_ok=True)
        part = target.with_name(target.name + ".part")
        part.unlink(missing_ok=True)
        url = f"/v1/jobs/{job_id}/results/{name}"
        etag = None
        for attempt in range(self.retries + 1):
            have = part.stat().st_size if part.exists() else 0
            headers = {}
            if have and etag:
                headers = {"Range": f"bytes={have}-", "If-Range": etag}
            try:
                with self._http.stream("GET", url, headers=headers) as r:
                    if r.status_code >= 400:
                        r.read()
                        raise error_from_response(r)
                    etag = r.headers.get("etag", etag)
                    with open(part, "ab" if r.status_code == 206 else "wb") as f:
                        for chunk in r.iter_bytes(1 << 20):
                            f.write(chunk)
                    expected = r.headers.get("content-range", "").rpartition("/")[2] or r.headers.get("content-length")
                if expected and expected.isdigit() and part.stat().st_size != int(expected):
                    raise httpx.ReadError(f"got {part.stat().st_size} of {expected} bytes")
                os.replace(part, target)
                return target
            except httpx.TransportError as exc:
                if attempt >= self.retries:
                    raise ConnectionFailed(f"download {url}: {exc}") from exc
                time.sleep(min(2.0, 0.2 * 2**attempt))
        raise AssertionError("unreachable")

    def download(self, job_id: str, dest: str | os.PathLike[str], *, hdf5: bool = True, vtu: bool = True,
                 partial: bool = False) -> Path:
        """Download a finished job's results into the directory ``dest``:
        ``results.vtkhdf``, and ``results.pvd`` + ``frames/*.vtu`` (from vtu.zip); for a study
        job ``summary.md``, ``results.csv`` and ``pareto.png``.
        ``partial=True`` takes what a running job has written so far (VTU frames only)."""
        dest = Path(dest)
        job = self.get(job_id)
        if not job.done and not partial:
            raise JobNotFinished(job)
        names = {a.name for a in self.results(job_id)}
        dest.mkdir(parents=True, exist_ok=True)
        if hdf5 and job.done and "results.vtkhdf" in names:
            self.download_file(job_id, "results.vtkhdf", dest / "results.vtkhdf")
        for name in STUDY_FILES:
            if job.done and name in names:
                self.download_file(job_id, name, dest / name)
        if vtu and "vtu.zip" in names:
            archive = self.download_file(job_id, "vtu.zip", dest / ".vtu.zip")
            try:
                with zipfile.ZipFile(archive) as zf:
                    for member in zf.infolist():
                        if member.is_dir():
                            continue
                        out = _safe_member(dest, member.filename)
                        out.parent.mkdir(parents=True, exist_ok=True)
                        with zf.open(member) as src, open(out, "wb") as dst:
                            while chunk := src.read(1 << 20):
                                dst.write(chunk)
            finally:
                archive.unlink(missing_ok=True)
        return dest
