"""The job store: one SQLite database (WAL) shared by the web process and the workers.

Every state change is one short transaction. Writers use ``BEGIN IMMEDIATE`` so two
processes never interleave a read-modify-write: a queued job is claimed by exactly one
worker, a cancel never races a claim, an idempotency key is inserted once.

States::

    queued ──claim──▶ running ──▶ succeeded | failed | cancelled
       │  ◀──requeue──┘ (worker lost or service stopped: continues from its checkpoint)
       └──────cancel──────────────────────────────▶ cancelled

Every change of state is appended to the job's ``history_json`` by a trigger (state, time,
attempt, reason, worker), so no code path can forget to record one.
"""

from __future__ import annotations

import functools
import json
import sqlite3
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Iterator

from .disk import NO_SPACE, is_disk_full

QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELLED = "queued", "running", "succeeded", "failed", "cancelled"
STATES = (QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELLED)
TERMINAL = frozenset((SUCCEEDED, FAILED, CANCELLED))

SCHEMA_VERSION = 4
"""1: the jobs table. 2: + ``kind`` ('case' | 'study'; version-1 rows become 'case').
3: + ``owner`` (earlier rows become 'anonymous'); idempotency keys unique per owner.
4: + ``history_json`` and the triggers that fill it (older rows start with an empty history)."""

ANONYMOUS = "anonymous"

KINDS = ("case", "study")

_TABLE = f"""
CREATE TABLE IF NOT EXISTS jobs (
    seq                 INTEGER PRIMARY KEY AUTOINCREMENT,
    id                  TEXT NOT NULL UNIQUE,
    owner               TEXT NOT NULL DEFAULT '{ANONYMOUS}',
    state               TEXT NOT NULL CHECK (state IN {STATES!r}),
    name                TEXT NOT NULL,
    source_json         TEXT NOT NULL,
    spec_json           TEXT NOT NULL,
    idempotency_key     TEXT,
    request_hash        TEXT,
    particles           INTEGER,
    n_steps             INTEGER,
    planned_frames      INTEGER,
    step                INTEGER NOT NULL DEFAULT 0,
    t                   REAL NOT NULL DEFAULT 0,
    t_end               REAL,
    eta_s               REAL,
    wall_s              REAL,
    frames              INTEGER NOT NULL DEFAULT 0,
    created_at          REAL NOT NULL,
    started_at          REAL,
    finished_at         REAL,
    updated_at          REAL NOT NULL,
    cancel_requested_at REAL,
    error               TEXT,
    worker_id           TEXT,
    worker_pid          INTEGER,
    attempts            INTEGER NOT NULL DEFAULT 0,
    kind                TEXT NOT NULL DEFAULT 'case' CHECK (kind IN {KINDS!r}),
    history_json        TEXT NOT NULL DEFAULT '[]',
    UNIQUE (owner, idempotency_key)
);
"""
_INDEXES = """
CREATE INDEX IF NOT EXISTS jobs_by_state ON jobs (state, seq);
CREATE INDEX IF NOT EXISTS jobs_by_owner ON jobs (owner, state, seq);
CREATE INDEX IF NOT EXISTS jobs_by_worker ON jobs (worker_id) WHERE state = 'running';
"""

_HISTORY_ENTRY = ("json_object('state', NEW.state, 'at', NEW.updated_at, 'attempt', NEW.attempts, "
                  "'reason', NEW.error, 'worker', NEW.worker_id)")
_HISTORY_TRIGGERS = f"""
CREATE TRIGGER IF NOT EXISTS jobs_history_on_insert AFTER INSERT ON jobs BEGIN
    UPDATE jobs SET history_json = json_array({_HISTORY_ENTRY}) WHERE seq = NEW.seq;
END;
CREATE TRIGGER IF NOT EXISTS jobs_history_on_update AFTER UPDATE OF state ON jobs
WHEN NEW.state IS NOT OLD.state BEGIN
    UPDATE jobs SET history_json = json_insert(NEW.history_json, '$[#]', {_HISTORY_ENTRY}) WHERE seq = NEW.seq;
END;
"""


@dataclass(frozen=True)
class JobRecord:
    seq: int
    id: str
    owner: str
    state: str
    name: str
    source_json: str
    spec_json: str
    idempotency_key: str | None
    request_hash: str | None
    particles: int | None
    n_steps: int | None
    planned_frames: int | None
    step: int
    t: float
    t_end: float | None
    eta_s: float | None
    wall_s: float | None
    frames: int
    created_at: float
    started_at: float | None
    finished_at: float | None
    updated_at: float
    cancel_requested_at: float | None
    error: str | None
    worker_id: str | None
    worker_pid: int | None
    attempts: int
    kind: str = "case"  # what spec_json holds: a CaseSpec ("case") or a StudySpec ("study")
    history_json: str = "[]"

    @property
    def history(self) -> list[dict[str, Any]]:
        """Every state the job went through: state, at (Unix time), attempt, reason, worker."""
        return json.loads(self.history_json)

    @property
    def terminal(self) -> bool:
        return self.state in TERMINAL

    @property
    def source(self) -> dict[str, Any]:
        return json.loads(self.source_json)

    @property
    def progress(self) -> float:
        if self.state == SUCCEEDED:
            return 1.0
        if not self.n_steps:
            return 0.0
        return min(1.0, max(0.0, self.step / self.n_steps))


_COLUMNS = [f.name for f in fields(JobRecord)]


class StoreError(Exception):
    pass


class IdempotencyMismatch(StoreError):
    """The Idempotency-Key was used before with a different request body."""

    def __init__(self, job_id: str):
        super().__init__(job_id)
        self.job_id = job_id


class QueueFull(StoreError):
    pass


class OwnerQueueFull(StoreError):
    """The owner has as many queued jobs as one owner may have."""


class UnknownCursor(StoreError):
    pass


class NotFound(StoreError):
    pass


class WrongState(StoreError):
    def __init__(self, job: JobRecord):
        super().__init__(job.state)
        self.job = job


class StoreFull(StoreError):
    """SQLite could not write: the disk is full (also after ``on_full`` freed what it could)."""

    def __init__(self) -> None:
        super().__init__(f"the job store cannot write: {NO_SPACE}")


def _retry_when_full(method: Callable[..., Any]) -> Callable[..., Any]:
    """A write that meets a full disk is tried once more if ``store.on_full()`` freed space;
    otherwise (or if it fails again) it raises :class:`StoreFull`."""

    @functools.wraps(method)
    def write(self: "Store", *args: Any, **kwargs: Any) -> Any:
        for attempt in (1, 2):
            try:
                return method(self, *args, **kwargs)
            except sqlite3.OperationalError as exc:
                if not is_disk_full(exc):
                    raise
                if attempt == 2 or self.on_full is None or not self.on_full():
                    raise StoreFull() from exc

    return write


def _record(row: sqlite3.Row | None) -> JobRecord | None:
    return None if row is None else JobRecord(**{k: row[k] for k in _COLUMNS})


class Store:
    """Thread-safe (one connection per thread) and process-safe (SQLite locking)."""

    def __init__(self, path: str | Path, *, busy_timeout_s: float = 30.0,
                 on_full: Callable[[], bool] | None = None):
        self.path = Path(path)
        self.busy_timeout_s = busy_timeout_s
        self.on_full = on_full  # frees disk space when a write meets a full disk; True if it did
        self._local = threading.local()

    # -- connections -------------------------------------------------------------------
    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=self.busy_timeout_s, isolation_level=None)
            conn.row_factory = sqlite3.Row
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=FULL")
            self._local.conn = conn
        return conn

    def close(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        conn = self._conn()
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
        except BaseException:
            if conn.in_transaction:  # SQLite may have rolled back itself (e.g. on a full disk)
                conn.execute("ROLLBACK")
            raise
        else:
            try:
                conn.execute("COMMIT")
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise

    def init(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        conn = self._conn()
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise StoreError(f"{self.path} has schema version {version}; this fpmflow knows up to {SCHEMA_VERSION}")
        # Idempotent DDL; only the web process runs it, before any worker starts.
        conn.executescript(_TABLE)
        with self._write() as c:
            columns = [row["name"] for row in c.execute("PRAGMA table_info(jobs)")]
            if "kind" not in columns:  # a version-1 database: every job in it is a case
                c.execute(f"ALTER TABLE jobs ADD COLUMN kind TEXT NOT NULL DEFAULT 'case' CHECK (kind IN {KINDS!r})")
                columns.append("kind")
            if "history_json" not in columns:
                c.execute("ALTER TABLE jobs ADD COLUMN history_json TEXT NOT NULL DEFAULT '[]'")
                columns.append("history_json")
            if "owner" not in columns:  # version 2: rebuild for the per-owner idempotency key
                c.execute("ALTER TABLE jobs RENAME TO jobs_v2")
                c.execute("DROP INDEX IF EXISTS jobs_by_state")
                c.execute("DROP INDEX IF EXISTS jobs_by_worker")
                c.execute(_TABLE.strip().rstrip(";"))
                kept = ", ".join(columns)
                c.execute(f"INSERT INTO jobs ({kept}) SELECT {kept} FROM jobs_v2")
                c.execute("DROP TABLE jobs_v2")
            for statement in filter(None, (x.strip() for x in _INDEXES.split(";"))):
                c.execute(statement)
            c.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
        conn.executescript(_HISTORY_TRIGGERS)

    # -- reads ---------------------------------------------------------------------------
    def get(self, job_id: str) -> JobRecord | None:
        return _record(self._conn().execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone())

    def list(self, limit: int, after: str | None = None, state: str | None = None,
             owner: str | None = None) -> tuple[list[JobRecord], bool]:
        """Newest first; ``after`` is the id of the last job of the previous page; ``owner``:
        only that owner's jobs (``None``: everyone's)."""
        conn = self._conn()
        where, args = [], []
        if owner is not None:
            where.append("owner = ?")
            args.append(owner)
        if after is not None:
            row = conn.execute("SELECT seq FROM jobs WHERE id = ?", (after,)).fetchone()
            if row is None:
                raise UnknownCursor(after)
            where.append("seq < ?")
            args.append(row["seq"])
        if state is not None:
            where.append("state = ?")
            args.append(state)
        sql = "SELECT * FROM jobs" + (" WHERE " + " AND ".join(where) if where else "")
        rows = conn.execute(sql + " ORDER BY seq DESC LIMIT ?", (*args, limit + 1)).fetchall()
        return [_record(r) for r in rows[:limit]], len(rows) > limit

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(STATES, 0)
        for row in self._conn().execute("SELECT state, count(*) AS n FROM jobs GROUP BY state"):
            out[row["state"]] = row["n"]
        return out

    def running(self) -> list[JobRecord]:
        rows = self._conn().execute("SELECT * FROM jobs WHERE state = 'running' ORDER BY seq").fetchall()
        return [_record(r) for r in rows]

    # -- web process ---------------------------------------------------------------------
    @_retry_when_full
    def create(
        self,
        *,
        job_id: str,
        name: str,
        source: dict[str, Any],
        spec_json: str,
        particles: int | None,
        n_steps: int | None,
        planned_frames: int | None,
        t_end: float | None,
        idempotency_key: str | None = None,
        request_hash: str | None = None,
        max_queued: int | None = None,
        max_queued_per_owner: int | None = None,
        kind: str = "case",
        owner: str = ANONYMOUS,
    ) -> tuple[JobRecord, bool]:
        """Insert a queued job; with an idempotency key this owner used before, return that job
        instead. Returns ``(job, created)``.
        """
        now = time.time()
        with self._write() as c:
            if idempotency_key is not None:
                old = _record(c.execute("SELECT * FROM jobs WHERE owner = ? AND idempotency_key = ?",
                                        (owner, idempotency_key)).fetchone())
                if old is not None:
                    if old.request_hash != request_hash:
                        raise IdempotencyMismatch(old.id)
                    return old, False
            if max_queued_per_owner is not None:
                n = c.execute("SELECT count(*) FROM jobs WHERE state = 'queued' AND owner = ?", (owner,)).fetchone()[0]
                if n >= max_queued_per_owner:
                    raise OwnerQueueFull(n)
            if max_queued is not None:
                n = c.execute("SELECT count(*) FROM jobs WHERE state = 'queued'").fetchone()[0]
                if n >= max_queued:
                    raise QueueFull(n)
            c.execute(
                "INSERT INTO jobs (id, owner, state, kind, name, source_json, spec_json, idempotency_key,"
                " request_hash, particles, n_steps, planned_frames, t_end, created_at, updated_at)"
                " VALUES (?, ?, 'queued', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (job_id, owner, kind, name, json.dumps(source, sort_keys=True), spec_json, idempotency_key,
                 request_hash, particles, n_steps, planned_frames, t_end, now, now),
            )
            job = _record(c.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone())
        return job, True

    @_retry_when_full
    def request_cancel(self, job_id: str) -> tuple[JobRecord, str]:
        """Cancel a queued job at once, or flag a running one for its worker.

        Returns ``(job, action)`` with action ``"cancelled"`` (was queued), ``"requested"``
        (running: the worker stops at its next step batch) or ``"none"`` (already cancelled).
        Raises :class:`NotFound`, or :class:`WrongState` for a job that succeeded or failed.
        """
        now = time.time()
        with self._write() as c:
            job = _record(c.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone())
            if job is None:
                raise NotFound(job_id)
            if job.state == QUEUED:
                c.execute(
                    "UPDATE jobs SET state = 'cancelled', cancel_requested_at = ?, finished_at = ?, updated_at = ?,"
                    " error = 'cancelled before it started' WHERE id = ?",
                    (now, now, now, job_id),
                )
                action = "cancelled"
            elif job.state == RUNNING:
                if job.cancel_requested_at is None:
                    c.execute("UPDATE jobs SET cancel_requested_at = ?, updated_at = ? WHERE id = ?",
                              (now, now, job_id))
                action = "requested"
            elif job.state == CANCELLED:
                action = "none"
            else:
                raise WrongState(job)
            job = _record(c.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone())
        return job, action

    @_retry_when_full
    def delete(self, job_id: str) -> JobRecord:
        """Remove a finished job's record (its files are the caller's business)."""
        with self._write() as c:
            job = _record(c.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone())
            if job is None:
                raise NotFound(job_id)
            if not job.terminal:
                raise WrongState(job)
            c.execute("DELETE FROM jobs WHERE id = ?", (job_id,))
        return job

    # -- workers -------------------------------------------------------------------------
    @_retry_when_full
    def claim(self, worker_id: str, pid: int, max_running_per_owner: int = 0) -> JobRecord | None:
        """Atomically move a queued job to ``running`` for this worker: the oldest of the owner
        with the fewest running jobs (fair share), skipping owners at ``max_running_per_owner``
        (0: no cap)."""
        now = time.time()
        with self._write() as c:
            row = c.execute(
                "SELECT q.id, (SELECT count(*) FROM jobs r WHERE r.state = 'running' AND r.owner = q.owner) AS busy"
                " FROM jobs q WHERE q.state = 'queued' AND (? = 0 OR busy < ?) ORDER BY busy, q.seq LIMIT 1",
                (max_running_per_owner, max_running_per_owner)).fetchone()
            if row is None:
                return None
            c.execute(
                "UPDATE jobs SET state = 'running', worker_id = ?, worker_pid = ?, started_at = ?, updated_at = ?,"
                " attempts = attempts + 1, error = NULL WHERE id = ? AND state = 'queued'",
                (worker_id, pid, now, now, row["id"]),
            )
            return _record(c.execute("SELECT * FROM jobs WHERE id = ?", (row["id"],)).fetchone())

    @_retry_when_full
    def report_progress(
        self, job_id: str, worker_id: str, *, step: int, n_steps: int, t: float, t_end: float,
        eta_s: float | None, wall_s: float | None, frames: int,
    ) -> str:
        """Store a progress snapshot. Returns ``"run"``, ``"cancel"`` (a cancel was
        requested) or ``"lost"`` (the job is no longer this worker's running job)."""
        rows = self._conn().execute(
            "UPDATE jobs SET step = ?, n_steps = ?, t = ?, t_end = ?, eta_s = ?, wall_s = ?, frames = ?,"
            " updated_at = ? WHERE id = ? AND state = 'running' AND worker_id = ?"
            " RETURNING cancel_requested_at",
            (step, n_steps, t, t_end, eta_s, wall_s, frames, time.time(), job_id, worker_id),
        ).fetchall()
        if not rows:
            return "lost"
        return "cancel" if rows[0][0] is not None else "run"

    @_retry_when_full
    def finish(self, job_id: str, worker_id: str, state: str, error: str | None = None,
               frames: int | None = None) -> bool:
        """End this worker's running job. False if it was not (any longer) this worker's."""
        assert state in TERMINAL
        now = time.time()
        with self._write() as c:
            cur = c.execute(
                "UPDATE jobs SET state = ?, error = ?, finished_at = ?, updated_at = ?, eta_s = NULL,"
                " frames = coalesce(?, frames),"
                " step = CASE WHEN ? = 'succeeded' AND n_steps IS NOT NULL THEN n_steps ELSE step END,"
                " t = CASE WHEN ? = 'succeeded' AND t_end IS NOT NULL THEN t_end ELSE t END"
                " WHERE id = ? AND state = 'running' AND worker_id = ?",
                (state, error, now, now, frames, state, state, job_id, worker_id),
            )
            return cur.rowcount == 1

    # -- supervisor ----------------------------------------------------------------------
    @_retry_when_full
    def requeue(self, reason: str, max_attempts: int, *, worker_id: str | None = None,
                cancel_reason: str | None = None, resume_as: str | None = None) -> dict[str, str]:
        """The running job(s) of ``worker_id`` (all running jobs if None: the service is starting)
        lost their worker: back to ``queued``, to continue from their checkpoint; ``cancelled``
        if a cancel had been requested; ``failed`` once started ``max_attempts`` times, with every
        reason it was interrupted. ``resume_as``: a requeued job is at once claimed again for that
        worker (an engine that restarted the job itself). Returns {job id: new state}."""
        now = time.time()
        where, args = ("worker_id = ?", (worker_id,)) if worker_id is not None else ("1", ())
        out = {}
        with self._write() as c:
            for job in map(_record, c.execute(f"SELECT * FROM jobs WHERE state = 'running' AND {where}", args)):
                if job.cancel_requested_at is not None:
                    state, error = CANCELLED, cancel_reason or reason
                elif job.attempts >= max_attempts:
                    earlier = [h["reason"] for h in job.history if h["state"] == QUEUED and h["reason"]]
                    state = FAILED
                    error = (f"gave up after {job.attempts} attempt{'s' if job.attempts != 1 else ''} "
                             f"(max_attempts {max_attempts}): " + "; ".join([*earlier, reason]))
                else:
                    state, error = QUEUED, reason
                terminal = state in TERMINAL
                c.execute(
                    "UPDATE jobs SET state = ?, error = ?, finished_at = ?, updated_at = ?, eta_s = NULL,"
                    " worker_id = CASE WHEN ? THEN worker_id END, worker_pid = CASE WHEN ? THEN worker_pid END"
                    " WHERE id = ?",
                    (state, error, now if terminal else None, now, terminal, terminal, job.id))
                if state == QUEUED and resume_as is not None:
                    c.execute("UPDATE jobs SET state = 'running', worker_id = ?, started_at = ?, updated_at = ?,"
                              " attempts = attempts + 1, error = NULL WHERE id = ?", (resume_as, now, now, job.id))
                    state = RUNNING
                out[job.id] = state
        return out
