"""Response models (for the OpenAPI document at /docs)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

JobState = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class JobLinks(BaseModel):
    self: str
    events: str
    cancel: str
    results: str
    spec: str


class JobTransition(BaseModel):
    state: JobState
    at: str
    attempt: int = Field(description="the attempt it belongs to (0: before the first start)")
    reason: str | None = Field(description="why: the error, the cancel, or what interrupted the attempt")
    worker: str | None


class JobView(BaseModel):
    id: str
    name: str
    state: JobState
    phase: Literal["compiling", "queued", "running", "succeeded", "failed", "cancelled"] = Field(
        description="the state, or 'compiling' for a queued job while the service compiles the solver")
    progress: float = Field(ge=0, le=1)
    step: int = Field(description="time steps done (a study: runs done)")
    n_steps: int | None = Field(description="time steps of the case (a study: its runs)")
    t: float = Field(description="simulated time, s (a study: of the run in progress)")
    t_end: float | None
    eta_s: float | None = Field(description="estimated seconds to go (running jobs)")
    frames: int = Field(description="output frames written")
    particles: int | None = Field(description="particles of the case (a study: of its largest run)")
    created_at: str
    started_at: str | None
    finished_at: str | None
    error: str | None = Field(description="why the job failed or was cancelled")
    cancel_requested: bool
    attempts: int = Field(description="times a worker started this job (more than 1: it lost a worker or the "
                                      "service stopped, and continued from its checkpoint)")
    history: list[JobTransition] = Field(description="every state the job went through, oldest first")
    kind: Literal["case", "study"] = Field("case", description="a case (preset or full case) or a study job")
    source: dict[str, Any] = Field(description='{"preset": name, "params": {...}}, {"case": name} or '
                                               '{"study": StudySpec}')
    links: JobLinks


class PageLinks(BaseModel):
    self: str
    next: str | None


class JobPage(BaseModel):
    items: list[JobView]
    next: str | None = Field(description="URL of the next (older) page, or null")
    links: PageLinks


class Artifact(BaseModel):
    name: str
    size: int | None
    media_type: str
    href: str
    ready: bool = Field(description="false while the job still writes it")
    frame: int | None = None
    time: float | None = None


class ArtifactList(BaseModel):
    job_id: str
    state: JobState
    frames: int
    artifacts: list[Artifact]


class DiskView(BaseModel):
    free_bytes: int = Field(description="free bytes on the data dir's filesystem")
    total_bytes: int
    min_free_bytes: int = Field(description="below this, new jobs are refused (FPMFLOW_MIN_FREE_BYTES)")
    reserve_bytes: int = Field(description="ballast size; running jobs stop below this (FPMFLOW_RESERVE_BYTES)")
    ballast: bool = Field(description="the ballast file is in place (false: released on a full disk)")
    accepting_jobs: bool = Field(description="free_bytes >= min_free_bytes")


class HealthView(BaseModel):
    status: Literal["ok", "degraded"]
    phase: Literal["starting", "compiling", "ready"] = Field(
        description="'compiling' until a worker has compiled the solver's kernels and can take jobs")
    version: str
    jobs: dict[str, int]
    workers: dict[str, Any]
    disk: DiskView


class FieldError(BaseModel):
    path: str = Field(description="dotted path of the bad field, e.g. case.time.t_end")
    pointer: str = Field(description="the same as a JSON pointer, e.g. #/case/time/t_end")
    message: str
    type: str


class Problem(BaseModel):
    """RFC 9457 problem details."""

    type: str
    title: str
    status: int
    detail: str | None = None
    instance: str | None = None
    errors: list[FieldError] | None = None
