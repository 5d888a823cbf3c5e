"""Executors run queued jobs. The web layer only talks to the small :class:`Executor` interface.

The store is the single source of truth for job state; an executor moves jobs from
``queued`` to a terminal state, reports progress into the store, and honours cancel
requests recorded there. :class:`LocalProcessExecutor` is the embedded default: N spawned
worker processes on this machine plus a supervisor thread. A distributed engine plugs in
by implementing the same five methods (see ``docs/service.md``).
"""

from __future__ import annotations

import abc
import gc
import logging
import multiprocessing
import os
import signal
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

from . import disk
from .errorlog import RepeatedErrorLog
from .locks import FileLock, LockBusy
from .settings import Settings
from .store import JobRecord, Store
from .worker import WorkerConfig, worker_main

log = logging.getLogger("fpmflow.executor")

RESTART_REASON = "interrupted by service restart"
SHUTDOWN_REASON = "interrupted by service shutdown"


@dataclass(frozen=True)
class ProgressSnapshot:
    state: str
    progress: float
    step: int
    n_steps: int | None
    t: float
    t_end: float | None
    eta_s: float | None
    frames: int

    @classmethod
    def of(cls, job: JobRecord) -> "ProgressSnapshot":
        return cls(job.state, job.progress, job.step, job.n_steps, job.t, job.t_end, job.eta_s, job.frames)


class Executor(abc.ABC):
    """What the web layer needs from an execution engine."""

    @abc.abstractmethod
    def start(self) -> None:
        """Start executing (and recover whatever the last shutdown left behind)."""

    def begin_shutdown(self) -> None:
        """The service got SIGTERM/SIGINT: stop taking jobs now (called from a signal handler)."""

    @abc.abstractmethod
    def shutdown(self) -> None:
        """Stop executing; running jobs go back to ``queued`` ("interrupted by service shutdown"),
        to continue from their checkpoints when a service starts again."""

    @abc.abstractmethod
    def submit(self, job: JobRecord) -> None:
        """A job was recorded as ``queued`` in the store: run it exactly once."""

    @abc.abstractmethod
    def cancel(self, job: JobRecord) -> None:
        """A cancel of a running job was recorded in the store: stop it at its next step batch."""

    @abc.abstractmethod
    def progress(self, job_id: str) -> ProgressSnapshot | None:
        """Latest progress of a job (``None``: unknown job)."""

    def health(self) -> dict[str, Any]:
        return {}

    def phase(self) -> str:
        """``"compiling"`` while no worker can take a job yet because the solver's kernels are
        being compiled, else ``"ready"``."""
        return "ready"


def executor_class(settings: Settings) -> type[Executor]:
    """The engine ``settings.executor`` names (Dask only imported when chosen)."""
    if settings.executor == "dask":
        from .dask_executor import DaskExecutor

        return DaskExecutor
    return LocalProcessExecutor


@dataclass
class _Worker:
    slot: int
    worker_id: str
    process: Any
    compiled: Any  # a multiprocessing Event, set once the worker's kernels are compiled
    started: float = field(default_factory=time.monotonic)

    @property
    def pid(self) -> int | None:
        return self.process.pid


def _exit_reason(pid: int | None, code: int | None) -> str:
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        how = f"was killed by {name}"
    else:
        how = f"exited with code {code}"
    return f"worker process {pid} {how} while running the job"


def _disk_note(settings: Settings) -> str:
    """Why a worker may have died: a full disk (HDF5 can crash the process on ENOSPC)."""
    try:
        free = disk.free_bytes(settings.jobs_dir)
    except OSError:
        return ""
    if free >= max(settings.reserve_bytes, 1):
        return ""
    return f" ({disk.NO_SPACE}: {disk.mib(free)} free in the data dir when it died)"


class LocalProcessExecutor(Executor):
    """N spawned worker processes, each claiming one job at a time from the SQLite store."""

    def __init__(self, settings: Settings, store: Store):
        self.settings = settings
        self.store = store
        self._ctx = multiprocessing.get_context("spawn")
        self._stop_event = self._ctx.Event()  # tells workers to stop (interrupting their job)
        self._wake_event = self._ctx.Event()  # tells idle workers a job was queued
        self._stopping = threading.Event()
        self._started = threading.Event()
        self._lock = threading.Lock()
        self._workers: dict[int, _Worker] = {}
        self._backoff: dict[int, float] = {}
        self._respawn_at: dict[int, float] = {}
        self._thread: threading.Thread | None = None
        self._boot = uuid.uuid4().hex[:8]
        self._spawned = 0
        self._workers_lock_path = settings.data_dir / "workers.lock"
        self._unrecorded: dict[str, tuple[str, str]] = {}  # dead worker id -> (reason, cancel reason)
        self._errors = RepeatedErrorLog(log)
        self.interrupted_at_start: dict[str, str] = {}  # job id: queued again, or failed or cancelled

    # -- Executor interface --------------------------------------------------------------
    def start(self) -> None:
        # Wait (bounded) until no worker of a previous service holds the workers lock, so
        # none of them can still write to a job we are about to mark as interrupted.
        try:
            FileLock(self._workers_lock_path).acquire(timeout_s=self.settings.orphan_wait_s).release()
        except LockBusy:
            raise RuntimeError(f"worker processes of an earlier service still hold {self._workers_lock_path}; "
                               "stop them before starting the service") from None
        self.interrupted_at_start = self.store.requeue(RESTART_REASON, self.settings.max_attempts)
        if self.interrupted_at_start:
            log.warning("job(s) left running by the last shutdown (%s): %s", RESTART_REASON,
                        ", ".join(f"{j} {state}" for j, state in self.interrupted_at_start.items()))
        self._thread = threading.Thread(target=self._supervise, name="fpmflow-supervisor", daemon=True)
        self._thread.start()
        self._started.wait(timeout=60)
        if self.settings.workers:
            self._wake_event.set()

    def begin_shutdown(self) -> None:
        self._stopping.set()  # only a threading.Event: safe in a signal handler

    def shutdown(self) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=self.settings.shutdown_grace_s + 15)
        # Drop the semaphores now, so that the resource tracker sees them released.
        self._stop_event = self._wake_event = None  # type: ignore[assignment]
        gc.collect()

    def submit(self, job: JobRecord) -> None:
        self._wake_event.set()

    def cancel(self, job: JobRecord) -> None:
        pass  # the flag is in the store; the worker sees it at its next progress report

    def progress(self, job_id: str) -> ProgressSnapshot | None:
        job = self.store.get(job_id)
        return None if job is None else ProgressSnapshot.of(job)

    def health(self) -> dict[str, Any]:
        running = {j.worker_id: j.id for j in self.store.running()}
        with self._lock:
            workers = [{"slot": w.slot, "id": w.worker_id, "pid": w.pid, "alive": w.process.is_alive(),
                        "phase": "ready" if w.compiled.is_set() else "compiling", "job": running.get(w.worker_id)}
                       for w in sorted(self._workers.values(), key=lambda w: w.slot)]
        return {"configured": self.settings.workers, "alive": sum(w["alive"] for w in workers), "workers": workers}

    def phase(self) -> str:
        with self._lock:
            workers = [w for w in self._workers.values() if w.process.is_alive()]
        if not workers or any(w.compiled.is_set() for w in workers):
            return "ready"
        return "compiling"

    # -- supervisor thread ---------------------------------------------------------------
    def _spawn(self, slot: int) -> None:
        self._spawned += 1
        worker_id = f"{self._boot}-{slot}-{self._spawned}"
        cfg = WorkerConfig(
            worker_id=worker_id, db_path=str(self.settings.db_path), jobs_dir=str(self.settings.jobs_dir),
            workers_lock=str(self._workers_lock_path), job_function=self.settings.job_function,
            study_function=self.settings.study_function,
            max_attempts=self.settings.max_attempts,
            progress_interval_s=self.settings.progress_interval_s, poll_interval_s=self.settings.poll_interval_s,
            parent_pid=os.getpid(), log_level=self.settings.log_level,
            numba_threads=self._numba_threads(), warm_up=self.settings.warm_up,
            compile_lock=str(self.settings.data_dir / "compile.lock"),
            max_running_per_owner=self.settings.max_running_per_owner, max_job_wall_s=self.settings.max_job_wall_s,
            min_free_bytes=self.settings.min_free_bytes, reserve_bytes=self.settings.reserve_bytes,
        )
        compiled = self._ctx.Event()
        proc = self._ctx.Process(target=worker_main,
                                 args=(cfg.to_dict(), self._stop_event, self._wake_event, compiled),
                                 name=f"fpmflow-worker-{slot}", daemon=True)
        proc.start()
        with self._lock:
            self._workers[slot] = _Worker(slot, worker_id, proc, compiled)
        log.info("started worker %s (pid %s)", worker_id, proc.pid)

    def _numba_threads(self) -> int | None:
        if self.settings.numba_threads:
            return self.settings.numba_threads
        if "NUMBA_NUM_THREADS" in os.environ:
            return None  # the operator's choice
        return max(1, (os.cpu_count() or 1) // max(1, self.settings.workers))

    def _supervise(self) -> None:
        # Every worker is spawned by this one thread: PR_SET_PDEATHSIG ties the workers'
        # lives to it, so no worker outlives a crashed service.
        try:
            for slot in range(self.settings.workers):
                self._spawn(slot)
        finally:
            self._started.set()
        while not self._stopping.is_set():
            # Each check on its own: one failing (e.g. the store on a full disk) must not stop the others.
            for check in (self._check_workers, self._record_deaths, self._check_cancel_deadlines):
                try:
                    check()
                except Exception as exc:  # never let the supervisor die
                    self._errors.failed(f"supervisor: {check.__name__}", exc)
                else:
                    self._errors.ok(f"supervisor: {check.__name__}")
            self._stopping.wait(self.settings.supervise_interval_s)
        self._stop_workers()

    def _check_workers(self) -> None:
        now = time.monotonic()
        for slot in range(self.settings.workers):
            with self._lock:
                w = self._workers.get(slot)
            if w is None:
                if now >= self._respawn_at.get(slot, 0):
                    self._spawn(slot)
                continue
            if w.process.is_alive():
                if now - w.started > 60:
                    self._backoff.pop(slot, None)
                continue
            w.process.join(timeout=0)
            code = w.process.exitcode
            log.error("worker %s (pid %s) died (exit code %s)", w.worker_id, w.pid, code)
            # Recorded by _record_deaths (retried while the store cannot write); the slot is refilled now.
            self._unrecorded[w.worker_id] = (
                _exit_reason(w.pid, code) + _disk_note(self.settings),
                f"cancelled; worker process {w.pid} was stopped before the job reached its next step batch "
                f"(cancel grace {self.settings.cancel_grace_s:g} s); the frames written before are kept",
            )
            with self._lock:
                del self._workers[slot]
            # A worker that dies right after starting is probably broken: back off.
            if now - w.started < 5:
                self._backoff[slot] = min(30.0, 2 * self._backoff.get(slot, 0.5))
                self._respawn_at[slot] = now + self._backoff[slot]
                log.error("worker slot %d crashed quickly; next start in %.1f s", slot, self._backoff[slot])
            else:
                self._respawn_at[slot] = now
                self._spawn(slot)

    def _record_deaths(self) -> None:
        """Requeue (or end) the jobs of dead workers in the store."""
        for worker_id, (reason, cancel_reason) in list(self._unrecorded.items()):
            ended = self.store.requeue(reason, self.settings.max_attempts, worker_id=worker_id,
                                       cancel_reason=cancel_reason)
            del self._unrecorded[worker_id]
            if ended:
                log.error("dead worker %s (%s): %s", worker_id, reason,
                          "; ".join(f"job {j} {state}" for j, state in ended.items()))

    def _check_cancel_deadlines(self) -> None:
        if not self.settings.workers:
            return
        now = time.time()
        for job in self.store.running():
            if job.cancel_requested_at is None or now - job.cancel_requested_at < self.settings.cancel_grace_s:
                continue
            with self._lock:
                w = next((w for w in self._workers.values() if w.worker_id == job.worker_id), None)
            if w is not None and w.process.is_alive():
                log.warning("job %s ignored its cancel for %.0f s: killing worker %s", job.id,
                            now - job.cancel_requested_at, w.worker_id)
                w.process.kill()

    def _stop_workers(self) -> None:
        self._stop_event.set()
        self._wake_event.set()
        deadline = time.monotonic() + self.settings.shutdown_grace_s
        with self._lock:
            workers = list(self._workers.values())
        for w in workers:
            w.process.join(timeout=max(0.0, deadline - time.monotonic()))
        for w in workers:
            if w.process.is_alive():
                log.warning("worker %s did not stop within %.0f s: killing it", w.worker_id,
                            self.settings.shutdown_grace_s)
                w.process.kill()
                w.process.join(timeout=5)
            try:
                self.store.requeue(SHUTDOWN_REASON, self.settings.max_attempts, worker_id=w.worker_id)
            except Exception:  # e.g. a full disk: the next start requeues the job
                log.exception("could not record the end of worker %s's job", w.worker_id)
        with self._lock:
            self._workers.clear()
