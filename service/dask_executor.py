"""A Dask distributed executor: jobs run as tasks on ``dask worker`` processes (``FPMFLOW_EXECUTOR=dask``).

The store stays in the service (workers never open SQLite): one service thread claims queued
jobs while the cluster has free threads, submits one task per case job (a study: one task
per run, then one that writes the report) and writes everything the tasks tell it into the
store. Channels between the service and a task (see docs/service.md):

* task → service: Dask's structured events, ``Worker.log_event(TOPIC, {...})``, received by
  ``Client.subscribe_topic``: "started" (with the worker's address) and, at most every
  ``progress_interval_s``, "progress" (step, time, ETA, frames);
* service → task: a ``distributed.Variable`` per job, "run <attempt>", "cancel" or "stop", read
  by the task at most every ``progress_interval_s`` (cooperative: it stops at its next step
  batch); a task of another attempt (one left running by a service that crashed) sees that it
  was superseded and stops too;
* the result: the task's return value, ``{"state", "error", "frames"}``.

A lost worker: the scheduler runs its task again on another worker; the task says "started"
a second time, the job's attempt is recorded (queued → running, with the reason) and the run
continues from its checkpoint (``service.jobs.run_case`` resumes). A study's runs lost with a
worker start again from t = 0 (they are short).

The data directory must be the same path on every worker (a shared filesystem): checked at
start and whenever workers join, by a token file each worker must read; a worker that cannot
is reported in /healthz and given no job.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .executor import RESTART_REASON, SHUTDOWN_REASON, Executor, ProgressSnapshot
from .settings import Settings
from .store import CANCELLED, FAILED, QUEUED, RUNNING, SUCCEEDED, JobRecord, Store
from .worker import JobCancelled, JobInterrupted, JobStopped, _describe, _num, import_function

log = logging.getLogger("fpmflow.dask")

TOPIC = "fpmflow"
CHECK_FILE = ".dask-data-dir-check"


# -- on the Dask workers ------------------------------------------------------------------
class _TaskChannel:
    """A task's side: events to the service, and the job's control variable read back (throttled)."""

    def __init__(self, job_id: str, attempt: str, key: str, interval_s: float):
        from distributed import Variable, get_worker

        self.worker = get_worker()
        self.job_id, self.attempt, self.key, self.interval_s = job_id, attempt, key, interval_s
        self.control = Variable(control_name(job_id))
        self.last = -float("inf")
        self.frames = 0
        self.where = "before the first step"

    def send(self, kind: str, **data: Any) -> None:
        self.worker.log_event(TOPIC, {"kind": kind, "job": self.job_id, "attempt": self.attempt, "key": self.key,
                                      "worker": self.worker.address, **data})

    def __call__(self, p: Any) -> None:
        """The progress callback of the job function."""
        self.frames = int(getattr(p, "frames", 0) or 0)
        self.where = getattr(p, "where", None) or (f"at step {getattr(p, 'step', '?')} of "
                                                   f"{getattr(p, 'n_steps', '?')} (t = {_num(getattr(p, 't', 0), 0):.6g} s)")
        now = time.monotonic()
        if now - self.last < self.interval_s:
            return
        self.last = now
        self.send("progress", step=int(getattr(p, "step", 0) or 0), n_steps=int(getattr(p, "n_steps", 0) or 0),
                  t=_num(getattr(p, "t", 0.0), 0.0), t_end=_num(getattr(p, "t_end", None)),
                  eta_s=_num(getattr(p, "eta_s", None)), wall_s=_num(getattr(p, "wall_s", None)), frames=self.frames)
        order = self.control.get(timeout=30)
        if order == "cancel":
            raise JobCancelled(f"cancelled by request {self.where}; {self.frames} frames kept")
        if order == "stop":
            raise JobInterrupted(f"{SHUTDOWN_REASON} {self.where}")
        if order != run_order(self.attempt):
            raise JobInterrupted(f"superseded by attempt {order!r} {self.where}")


def run_case_task(job_id: str, attempt: str, spec_json: str, out_dir: str, job_function: str,
                  interval_s: float) -> dict[str, Any]:
    """A case job on a Dask worker: the job function (which resumes from a checkpoint)."""
    import fpm_core

    channel = _TaskChannel(job_id, attempt, attempt, interval_s)
    channel.send("started")
    try:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        import_function(job_function)(fpm_core.CaseSpec.model_validate_json(spec_json), Path(out_dir), channel)
    except JobCancelled as stop:
        return {"state": CANCELLED, "error": str(stop), "frames": channel.frames}
    except JobInterrupted as stop:
        return {"state": QUEUED, "error": str(stop), "frames": channel.frames}
    except Exception as exc:  # the solver failed (RunError) or the job function is broken
        return {"state": FAILED, "error": _describe(exc), "frames": channel.frames}
    return {"state": SUCCEEDED, "error": None, "frames": channel.frames}


def run_study_point(job_id: str, attempt: str, key: str, item: Any, runs_dir: str, interval_s: float) -> Any:
    """One run of a study on a Dask worker: its StudyRow, or the JobStopped that ended it."""
    from fpm_core.report import measure

    channel = _TaskChannel(job_id, attempt, key, interval_s)
    channel.send("started")
    try:
        return measure(item.case, item.re, item.method, item.resolution, Path(runs_dir), progress=channel)
    except JobStopped as stop:
        return stop


def write_study_task(out_dir: str, cases: list, methods: list, rows: list) -> str:
    from fpm_core.report import write_study_report

    return str(write_study_report(out_dir, rows, cases, methods))


def _sees(path: str, token: str) -> dict[str, Any]:
    """On a worker: is the service's data directory there, with the same check file? And its pid."""
    try:
        sees = Path(path).read_text() == token
    except OSError:
        sees = False
    return {"sees_data_dir": sees, "pid": os.getpid()}


def control_name(job_id: str) -> str:
    return f"fpmflow-control-{job_id}"


def run_order(attempt: str) -> str:
    return f"run {attempt}"


# -- in the service -----------------------------------------------------------------------
@dataclass
class _Flight:
    job: JobRecord
    worker_id: str  # the store's worker id of this job's current attempt
    futures: list[Any]
    control: Any
    total: int = 1
    done: dict[str, Any] = field(default_factory=dict)  # task key -> result (a study's runs)
    starts: dict[str, int] = field(default_factory=dict)
    address: str | None = None
    cancelled: bool = False
    report: Any = None


class DaskExecutor(Executor):
    """Jobs as tasks of a Dask cluster (``settings.scheduler``); see the module docstring."""

    def __init__(self, settings: Settings, store: Store):
        self.settings, self.store = settings, store
        self._inbox: queue.Queue = queue.Queue()
        self._flights: dict[str, _Flight] = {}
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._boot = uuid.uuid4().hex[:8]
        self._dispatched = 0
        self._token = uuid.uuid4().hex
        self._workers: dict[str, dict[str, Any]] = {}  # address -> info + "sees_data_dir"
        self.client: Any = None

    # -- Executor interface ---------------------------------------------------------------
    def start(self) -> None:
        from distributed import Client

        self.client = Client(self.settings.scheduler, timeout=30, set_as_default=False)
        (self.settings.data_dir / CHECK_FILE).write_text(self._token)
        self._check_workers()
        requeued = self.store.requeue(RESTART_REASON, self.settings.max_attempts)
        if requeued:
            log.warning("job(s) left running by the last shutdown: %s",
                        ", ".join(f"{j} {state}" for j, state in requeued.items()))
        self.client.subscribe_topic(TOPIC, lambda event: self._inbox.put(("event", event[1])))
        self._thread = threading.Thread(target=self._loop, name="fpmflow-dask", daemon=True)
        self._thread.start()

    def begin_shutdown(self) -> None:
        self._stopping.set()

    def shutdown(self) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=self.settings.shutdown_grace_s + 15)
        if self.client is not None:
            self.client.close()

    def submit(self, job: JobRecord) -> None:
        self._inbox.put(("wake", None))

    def cancel(self, job: JobRecord) -> None:
        self._inbox.put(("cancel", job.id))

    def progress(self, job_id: str) -> ProgressSnapshot | None:
        job = self.store.get(job_id)
        return None if job is None else ProgressSnapshot.of(job)

    def health(self) -> dict[str, Any]:
        jobs = {f.address: jid for jid, f in list(self._flights.items()) if f.address}
        workers = [{"id": address, "address": address, "pid": info.get("pid"), "nthreads": info.get("nthreads"),
                    "sees_data_dir": info["sees_data_dir"], "alive": info["sees_data_dir"], "job": jobs.get(address)}
                   for address, info in sorted(self._workers.items())]
        return {"executor": "dask", "scheduler": self.settings.scheduler, "configured": self.settings.workers,
                "alive": sum(w["sees_data_dir"] for w in workers), "workers": workers}

    # -- the service thread -------------------------------------------------------------------
    def _loop(self) -> None:
        next_check = 0.0
        while not self._stopping.is_set():
            try:
                if time.monotonic() >= next_check:
                    self._check_workers()
                    self._check_cancels()
                    next_check = time.monotonic() + self.settings.supervise_interval_s * 4
                self._dispatch()
                self._handle(self._inbox.get(timeout=self.settings.poll_interval_s))
            except queue.Empty:
                pass
            except Exception:  # never let the loop die
                log.exception("dask executor loop failed")
        self._stop_flights()

    def _handle(self, item: tuple[str, Any]) -> None:
        kind, payload = item
        if kind == "event":
            self._on_event(payload)
        elif kind == "done":
            self._on_done(*payload)
        elif kind == "cancel":
            flight = self._flights.get(payload)
            if flight is not None:
                self._cancel(flight)

    def _check_workers(self) -> None:
        info = self.client.scheduler_info(n_workers=-1)["workers"] if self.client else {}
        new = sorted(set(info) - set(self._workers))
        if new:
            seen = self.client.run(_sees, str(self.settings.data_dir / CHECK_FILE), self._token, workers=new,
                                   on_error="return")
            for address in new:
                answer = seen.get(address)
                answer = answer if isinstance(answer, dict) else {"sees_data_dir": False, "pid": None}
                if not answer["sees_data_dir"]:
                    log.error("Dask worker %s cannot see the data directory %s (it must be on a filesystem shared "
                              "with the service): it gets no job", address, self.settings.data_dir)
                self._workers[address] = {**info[address], **answer}
        for address in set(self._workers) - set(info):
            del self._workers[address]

    def _usable(self) -> list[str]:
        return [a for a, w in self._workers.items() if w["sees_data_dir"]]

    def _dispatch(self) -> None:
        usable = self._usable()
        capacity = sum(int(self._workers[a].get("nthreads") or 1) for a in usable)
        while not self._stopping.is_set() and len(self._flights) < capacity:
            self._dispatched += 1
            worker_id = f"dask-{self._boot}-{self._dispatched}"
            job = self.store.claim(worker_id, os.getpid())
            if job is None:
                return
            self._launch(job, worker_id, usable)

    def _launch(self, job: JobRecord, worker_id: str, usable: list[str]) -> None:
        from distributed import Variable

        control = Variable(control_name(job.id), client=self.client)
        control.set(run_order(worker_id))
        out_dir = str(self.settings.jobs_dir / job.id)
        options = {"workers": usable, "allow_other_workers": False, "pure": False}
        interval = self.settings.progress_interval_s
        if job.kind == "study":
            from fpm_core.report import StudySpec, study_size

            items = study_size(StudySpec.model_validate_json(job.spec_json)).items
            Path(out_dir).mkdir(parents=True, exist_ok=True)
            futures = [self.client.submit(run_study_point, job.id, worker_id, f"{worker_id}-run{k}", item,
                                          str(Path(out_dir) / "runs"), interval, key=f"{worker_id}-run{k}", **options)
                       for k, item in enumerate(items)]
        else:
            futures = [self.client.submit(run_case_task, job.id, worker_id, job.spec_json, out_dir,
                                          self.settings.job_function, interval, key=worker_id, **options)]
        flight = self._flights[job.id] = _Flight(job, worker_id, futures, control, total=len(futures))
        for future in futures:
            future.add_done_callback(lambda f, job_id=job.id: self._inbox.put(("done", (job_id, f))))
        log.info("job %s (%s): %d task(s) submitted as %s", job.id, job.name, flight.total, worker_id)

    def _on_event(self, event: dict[str, Any]) -> None:
        flight = self._flights.get(event.get("job"))
        if flight is None or event.get("attempt") != flight.worker_id:  # not (or no longer) ours
            return
        if event["kind"] == "started":
            key = event["key"]
            flight.starts[key] = flight.starts.get(key, 0) + 1
            lost, flight.address = flight.address, event["worker"]
            if flight.starts[key] > 1 and flight.job.kind == "case":
                state = self.store.requeue(f"Dask worker {lost} was lost while running the job",
                                           self.settings.max_attempts, worker_id=flight.worker_id,
                                           resume_as=flight.worker_id).get(flight.job.id)
                log.warning("job %s: restarted on %s after losing %s: %s", flight.job.id, flight.address, lost, state)
                if state != RUNNING:
                    self._cancel(flight)
        elif event["kind"] == "progress" and flight.job.kind == "case":
            answer = self.store.report_progress(
                flight.job.id, flight.worker_id, step=event["step"], n_steps=event["n_steps"], t=event["t"],
                t_end=event["t_end"], eta_s=event["eta_s"], wall_s=event["wall_s"], frames=event["frames"])
            if answer == "cancel":
                self._cancel(flight)

    def _on_done(self, job_id: str, future: Any) -> None:
        flight = self._flights.get(job_id)
        if flight is None or future.cancelled():
            return
        if future.status == "error":
            result: Any = {"state": FAILED, "error": f"Dask task failed: {_describe(future.exception())}", "frames": None}
        else:
            result = future.result()
        if flight.job.kind == "case":
            self._end(flight, result)
        elif future is flight.report:
            self._end(flight, result if isinstance(result, dict) else {"state": SUCCEEDED, "error": None,
                                                                        "frames": 0})
        else:
            self._study_point_done(flight, future.key, result)

    def _study_point_done(self, flight: _Flight, key: str, result: Any) -> None:
        if isinstance(result, dict):  # the run's task failed
            self._end(flight, result)
            return
        flight.done[key] = result
        runs = sum(not isinstance(r, JobStopped) for r in flight.done.values())
        if not flight.cancelled:
            answer = self.store.report_progress(
                flight.job.id, flight.worker_id, step=runs, n_steps=flight.total, t=0.0, t_end=flight.job.t_end,
                eta_s=None, wall_s=None, frames=0)
            if answer == "cancel":
                self._cancel(flight)
                return
        self._study_next(flight)

    def _study_next(self, flight: _Flight) -> None:
        """All runs accounted for: the report task, or the end of a cancelled study."""
        if len(flight.done) < flight.total or flight.report is not None:
            return
        rows = [flight.done[f.key] for f in flight.futures]
        if flight.cancelled or any(isinstance(r, JobStopped) for r in rows):
            runs = sum(not isinstance(r, JobStopped) for r in rows)
            self._end(flight, {"state": CANCELLED, "error": f"cancelled by request after {runs} of {flight.total} "
                                                            "runs", "frames": 0})
            return
        from fpm_core.report import StudySpec

        spec = StudySpec.model_validate_json(flight.job.spec_json)
        flight.report = self.client.submit(write_study_task, str(self.settings.jobs_dir / flight.job.id),
                                           spec.case_list(), spec.methods, rows, key=f"{flight.worker_id}-report",
                                           workers=self._usable(), pure=False)
        flight.report.add_done_callback(lambda f, job_id=flight.job.id: self._inbox.put(("done", (job_id, f))))

    def _end(self, flight: _Flight, result: dict[str, Any]) -> None:
        job_id = flight.job.id
        if result["state"] == QUEUED:  # stopped with the service
            self.store.requeue(result["error"], self.settings.max_attempts, worker_id=flight.worker_id)
        else:
            if flight.cancelled and result["state"] == FAILED:
                result = {**result, "state": CANCELLED}
            self.store.finish(job_id, flight.worker_id, result["state"], result["error"], frames=result["frames"])
        for future in flight.futures:
            future.cancel()
        flight.control.delete()
        del self._flights[job_id]
        log.info("job %s: %s%s", job_id, result["state"], f" ({result['error']})" if result["error"] else "")

    def _cancel(self, flight: _Flight) -> None:
        """Cooperative: the running task stops at its next step batch; tasks not started are dropped."""
        if flight.cancelled:
            return
        flight.cancelled = True
        flight.control.set("cancel")
        if flight.job.kind == "case":
            if not flight.starts:
                flight.futures[0].cancel()
                self._end(flight, {"state": CANCELLED, "error": "cancelled by request before it started",
                                   "frames": 0})
            return
        for future in flight.futures:
            if future.key not in flight.done and future.key not in flight.starts:
                future.cancel()
                flight.done[future.key] = JobCancelled("not started")
        self._study_next(flight)

    def _check_cancels(self) -> None:
        for job in self.store.running():
            flight = self._flights.get(job.id)
            if flight is not None and job.cancel_requested_at is not None:
                self._cancel(flight)

    def _stop_flights(self) -> None:
        """Service shutdown: every task stops at its next step batch; the jobs go back to the queue."""
        for flight in self._flights.values():
            flight.control.set("stop")
        deadline = time.monotonic() + self.settings.shutdown_grace_s
        while self._flights and time.monotonic() < deadline:
            try:
                self._handle(self._inbox.get(timeout=0.1))
            except queue.Empty:
                pass
        for flight in list(self._flights.values()):
            self.store.requeue(SHUTDOWN_REASON, self.settings.max_attempts, worker_id=flight.worker_id)
            for future in flight.futures:
                future.cancel()
        self._flights.clear()
