"""A worker process: claims one queued job at a time from the store and runs it.

Runs in a *spawned* process (never in the web process). Progress goes to the store, at
most every ``progress_interval_s``; the answer to each progress write says whether a cancel
was requested, and then the progress callback raises :class:`JobCancelled`, which stops the
solver at its current step batch (every frame written so far stays on disk). A run stopped
by the service's shutdown goes back to ``queued`` and continues from its checkpoint later.
"""

from __future__ import annotations

import ctypes
import importlib
import logging
import math
import os
import signal
import sys
import threading
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

from . import disk
from .locks import FileLock, LockBusy
from .store import CANCELLED, FAILED, QUEUED, SUCCEEDED, JobRecord, Store, StoreFull

log = logging.getLogger("fpmflow.worker")

_TERMINATE = threading.Event()  # set by SIGTERM: finish like a service shutdown


@dataclass(frozen=True)
class WorkerConfig:
    worker_id: str
    db_path: str
    jobs_dir: str
    workers_lock: str
    job_function: str
    progress_interval_s: float
    poll_interval_s: float
    parent_pid: int
    log_level: str = "info"
    numba_threads: int | None = None
    study_function: str = "service.jobs:run_study"
    warm_up: bool = True
    compile_lock: str = ""
    max_running_per_owner: int = 0
    max_job_wall_s: float = math.inf
    min_free_bytes: int = 0  # no queued job is taken with less free space in jobs_dir
    reserve_bytes: int = 0  # a running job stops, failed, with less free space in jobs_dir
    max_attempts: int = 3

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class JobStopped(Exception):
    """Raised from the progress callback to stop a run."""


class JobCancelled(JobStopped):
    pass


class JobInterrupted(JobStopped):
    pass


class JobOutOfSpace(JobStopped):
    pass


def import_function(path: str) -> Callable[..., Any]:
    module, _, name = path.partition(":")
    if not module or not name:
        raise ValueError(f"job function must be 'module:function', got {path!r}")
    obj: Any = importlib.import_module(module)
    for part in name.split("."):
        obj = getattr(obj, part)
    if not callable(obj):
        raise TypeError(f"{path} is not callable")
    return obj


def _die_with_parent() -> None:
    """Linux: get SIGKILL when the thread that spawned us (the supervisor) goes away."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _num(value: Any, default: float | None = None) -> float | None:
    try:
        f = float(value)
    except (TypeError, ValueError):
        return default
    return f if math.isfinite(f) else default


class Reporter:
    """The progress callback handed to the job function."""

    def __init__(self, store: Store, job: JobRecord, cfg: WorkerConfig, stop_event: Any):
        self.store, self.job, self.cfg, self.stop_event = store, job, cfg, stop_event
        self.last_write = -math.inf
        self.last: Any = None
        self.stopped: tuple[str, str] | None = None  # (state, message) once we asked the run to stop
        self.lost = False
        self.started = time.monotonic()

    def _where(self) -> str:
        p = self.last
        if p is None:
            return "before the first step"
        where = getattr(p, "where", None)  # a study's progress says which run it is in
        if isinstance(where, str):
            return where
        n = getattr(p, "n_steps", None)
        return f"at step {getattr(p, 'step', '?')}{f' of {n}' if n else ''} (t = {_num(getattr(p, 't', 0), 0):.6g} s)"

    def frames(self) -> int | None:
        return None if self.last is None else int(getattr(self.last, "frames", 0) or 0)

    def kept(self) -> str:
        kept = getattr(self.last, "kept", None)
        if isinstance(kept, str):
            return kept
        frames = self.frames() or 0
        return f"{frames} frame{'s' if frames != 1 else ''} kept"

    def out_of_space(self) -> str:
        return f"{disk.NO_SPACE} {self._where()}; {self.kept()}"

    def _stop(self, exc_type: type[JobStopped], state: str, message: str) -> None:
        self.stopped = (state, message)
        raise exc_type(message)

    def __call__(self, p: Any) -> None:
        self.last = p
        if self.stop_event.is_set() or _TERMINATE.is_set():
            self._stop(JobInterrupted, QUEUED, f"interrupted by service shutdown {self._where()}")
        if os.getppid() != self.cfg.parent_pid:
            self._stop(JobInterrupted, QUEUED, f"interrupted: the service process died {self._where()}")
        if self.cfg.reserve_bytes and disk.free_bytes(Path(self.cfg.jobs_dir)) < self.cfg.reserve_bytes:
            self._stop(JobOutOfSpace, FAILED, f"{self.out_of_space()} (less than the "
                       f"{disk.mib(self.cfg.reserve_bytes)} reserve free; FPMFLOW_RESERVE_BYTES)")
        now = time.monotonic()
        if now - self.started > self.cfg.max_job_wall_s:
            self._stop(JobStopped, FAILED, f"budget exceeded: the job ran longer than this service's wall-clock "
                                           f"limit of {self.cfg.max_job_wall_s:g} s (FPMFLOW_MAX_JOB_WALL_S), stopped "
                                           f"{self._where()}; the frames written before are kept")
        if now - self.last_write < self.cfg.progress_interval_s:
            return
        self.last_write = now
        self.write()

    def write(self) -> None:
        p = self.last
        if p is None:
            return
        answer = self.store.report_progress(
            self.job.id, self.cfg.worker_id,
            step=int(getattr(p, "step", 0) or 0), n_steps=int(getattr(p, "n_steps", 0) or 0),
            t=_num(getattr(p, "t", 0.0), 0.0), t_end=_num(getattr(p, "t_end", None)),
            eta_s=_num(getattr(p, "eta_s", None)), wall_s=_num(getattr(p, "wall_s", None)),
            frames=int(getattr(p, "frames", 0) or 0),
        )
        if answer == "cancel":
            self._stop(JobCancelled, CANCELLED, f"cancelled by request {self._where()}; {self.kept()}")
        if answer == "lost":  # someone else ended the job (e.g. a restarted service): just stop
            self.lost = True
            self._stop(JobInterrupted, FAILED, "the job is no longer assigned to this worker")


def _describe(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _load_spec(job: JobRecord) -> Any:
    if job.kind == "study":
        from fpm_core.report import StudySpec

        return StudySpec.model_validate_json(job.spec_json)
    import fpm_core

    return fpm_core.CaseSpec.model_validate_json(job.spec_json)


def run_one(store: Store, job: JobRecord, cfg: WorkerConfig, functions: dict[str, Callable[..., Any]],
            stop_event: Any) -> str:
    """Run one claimed job with the job function of its kind (``functions = {"case": f, "study": g}``)."""
    reporter = Reporter(store, job, cfg, stop_event)
    state, error = SUCCEEDED, None
    out_dir = Path(cfg.jobs_dir) / job.id
    log.info("job %s (%s): started", job.id, job.name)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        spec = _load_spec(job)
        functions[job.kind](spec, out_dir, reporter)
    except JobStopped:
        pass
    except Exception as exc:  # the solver failed (RunError), the disk is full, or the job function is broken
        if disk.is_disk_full(exc):
            state, error = FAILED, reporter.out_of_space()
            log.warning("job %s failed: %s (%s)", job.id, error, _describe(exc))
        else:
            state, error = FAILED, _describe(exc)
            log.warning("job %s failed: %s\n%s", job.id, error, traceback.format_exc())
    if reporter.stopped is not None:  # wins even if the job function re-wrapped our exception
        state, error = reporter.stopped
    if reporter.lost:
        pass
    elif state == QUEUED:  # stopped with the service: the next one continues from the checkpoint
        state = store.requeue(error, cfg.max_attempts, worker_id=cfg.worker_id).get(job.id, state)
    else:
        _record_end(store, job, cfg, stop_event, state, error, reporter.frames())
    log.info("job %s: %s%s", job.id, state, f" ({error})" if error else "")
    return state


def _use_threads(n: int) -> None:
    """Run this process's parallel kernels on n threads (numba.set_num_threads, capped at the
    pool size): NUMBA_NUM_THREADS may not be changed once numba is imported, and with the
    ``fpmflow`` console script it is, before this function runs (spawn imports the main module)."""
    import numba

    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))


def _compile(cfg: WorkerConfig) -> None:
    """Compile (or load from Numba's cache) the solver's kernels before taking a job. One worker
    at a time: the first compiles into the cache, the others then load from it."""
    from .warmup import warm

    t0 = time.monotonic()
    try:
        lock = FileLock(cfg.compile_lock).acquire(timeout_s=900.0, poll_s=0.2)
    except LockBusy:
        lock = None  # compile anyway
    try:
        warm(verbose=False)
    except Exception as exc:  # a job will compile what it needs; say why it will be slow
        log.error("compiling the solver's kernels failed (%s); jobs compile them as they run", _describe(exc))
    finally:
        if lock is not None:
            lock.release()
    log.info("solver kernels ready in %.1f s", time.monotonic() - t0)


def _record_end(store: Store, job: JobRecord, cfg: WorkerConfig, stop_event: Any, state: str, error: str | None,
                frames: int | None) -> None:
    """store.finish, waiting (bounded by a service stop) while the disk is too full to record it:
    deleting finished jobs frees space, and then the job's end is recorded."""
    waiting_since = None
    while True:
        try:
            store.finish(job.id, cfg.worker_id, state, error, frames=frames)
        except StoreFull:
            if waiting_since is None:
                waiting_since = time.monotonic()
                log.error("job %s ended (%s) but the store cannot record it: %s; retrying every %g s until space "
                          "is freed (delete finished jobs)", job.id, state, disk.NO_SPACE, cfg.poll_interval_s)
        else:
            if waiting_since is not None:
                log.info("job %s: end recorded after %.0f s", job.id, time.monotonic() - waiting_since)
            return
        if stop_event.wait(cfg.poll_interval_s) or _TERMINATE.is_set():
            return  # the service records it as interrupted at its next start


def _claim(store: Store, cfg: WorkerConfig) -> JobRecord | None:
    """The next queued job, unless the disk is too full to run one (then the job stays queued)."""
    if cfg.min_free_bytes and disk.free_bytes(Path(cfg.jobs_dir)) < cfg.min_free_bytes:
        return None
    try:
        return store.claim(cfg.worker_id, os.getpid(), cfg.max_running_per_owner)
    except StoreFull:
        return None


def worker_main(cfg_dict: dict[str, Any], stop_event: Any, wake_event: Any, compiled: Any = None) -> None:
    cfg = WorkerConfig(**cfg_dict)
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the web process, which stops us
    signal.signal(signal.SIGTERM, lambda *_: _TERMINATE.set())  # e.g. systemd signalling the whole group
    logging.basicConfig(level=cfg.log_level.upper() if cfg.log_level != "trace" else "DEBUG",
                        format=f"%(asctime)s %(levelname)s [worker {cfg.worker_id} pid {os.getpid()}] %(message)s",
                        stream=sys.stderr)
    if os.getppid() != cfg.parent_pid:
        return
    if cfg.numba_threads:
        _use_threads(cfg.numba_threads)
    lock = FileLock(cfg.workers_lock).acquire(shared=True, timeout_s=10.0)
    store = Store(cfg.db_path, on_full=disk.Ballast(Path(cfg.db_path).parent, cfg.reserve_bytes).release)
    functions = {"case": import_function(cfg.job_function), "study": import_function(cfg.study_function)}
    if cfg.warm_up:
        _compile(cfg)
    if compiled is not None:
        compiled.set()
    log.info("ready")
    try:
        while not (stop_event.is_set() or _TERMINATE.is_set()) and os.getppid() == cfg.parent_pid:
            wake_event.clear()
            job = _claim(store, cfg)
            if job is None:
                wake_event.wait(cfg.poll_interval_s)
                continue
            run_one(store, job, cfg, functions, stop_event)
    finally:
        store.close()
        lock.release()
