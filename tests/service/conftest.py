"""Fixtures: real ``python -m service`` processes on 127.0.0.1 (free port, data dir in tmp).

Every wait is a bounded poll; every server is stopped (then killed) at teardown.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

import httpx
import pytest

REPO = Path(__file__).resolve().parents[2]
CLIENTS = REPO / "clients"
if str(CLIENTS) not in sys.path:  # the client distribution, when not pip-installed
    sys.path.insert(0, str(CLIENTS))

TINY = {"preset": "poiseuille", "params": {"resolution": 10, "t_end": 0.002}}
"""12 particles, 20 steps, 2 frames: well under a second once Numba's cache is warm."""

LONG = {"preset": "poiseuille", "params": {"resolution": 20, "t_end": 10.0}}
"""220 particles, 100 000 steps, a frame every 100: runs for a minute or more, writing frames all along."""

DISK_ENV = {"FPMFLOW_MIN_FREE_BYTES": str(32 * 2**20), "FPMFLOW_RESERVE_BYTES": str(2**20)}
"""Free-space thresholds of the test servers: independent of the defaults, small enough for any CI disk."""


RESUMABLE_STEPS, RESUMABLE_FRAMES = 20_000, 201
"""Time steps and frames of :func:`resumable` at its default t_end."""


def resumable(t_end: float = 2.0, checkpoint_steps: int = 500) -> dict:
    """LONG's channel to ``t_end`` (2 s: 20 000 steps, 201 frames, a few seconds of work on an idle
    machine — long enough that a test still finds it running after its eighth frame) as a full
    case, with a checkpoint every ``checkpoint_steps`` steps."""
    import fpm_core
    from fpm_core.spec import CheckpointSpec

    spec = fpm_core.preset("poiseuille", resolution=20, t_end=t_end)
    output = spec.output.model_copy(update={"checkpoint": CheckpointSpec(every_steps=checkpoint_steps,
                                                                         every_seconds=None)})
    return {"case": spec.model_copy(update={"output": output}).model_dump(mode="json")}


def assert_same_results(server: "Server", job_id: str, reference_id: str, tmp_path: Path) -> int:
    """Every frame of two jobs' results.vtkhdf is bitwise the same; returns the frame count."""
    import numpy as np

    import fpm_core

    results = []
    for jid in (job_id, reference_id):
        r = server.client.get(f"/v1/jobs/{jid}/results/results.vtkhdf")
        assert r.status_code == 200, r.text
        (tmp_path / jid).mkdir(exist_ok=True)
        (tmp_path / jid / "results.vtkhdf").write_bytes(r.content)
        results.append(fpm_core.Result.open(tmp_path / jid))
    got, ref = results
    assert got.n_frames == ref.n_frames
    np.testing.assert_array_equal(got.steps, ref.steps)
    np.testing.assert_array_equal(got.times, ref.times)
    for k in range(ref.n_frames):
        a, b = got.frame(k), ref.frame(k)
        for name in b:
            assert np.array_equal(a[name], b[name]), f"frame {k}: {name} differs"
    return ref.n_frames


HANG_CASE_NAME = "hang"
"""A case of this name makes tests.service.fake_jobs.dispatch stop calling progress."""


def wait_for(predicate: Callable[[], Any], timeout: float, interval: float = 0.05, what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """One service process (its own process group: web process + workers)."""

    def __init__(self, data_dir: Path, workers: int = 2, env: dict[str, str] | None = None):
        self.data_dir = data_dir
        self.workers = workers
        self.extra_env = env or {}
        self.proc: subprocess.Popen | None = None
        self.port = 0
        self.log_path = data_dir.parent / f"{data_dir.name}-service.log"
        self.client: httpx.Client | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 90.0) -> "Server":
        self.port = free_port()
        env = {**os.environ, "FPMFLOW_LOG_LEVEL": "info", "PYTHONUNBUFFERED": "1",
               "FPMFLOW_SHUTDOWN_GRACE_S": "5", "FPMFLOW_ORPHAN_WAIT_S": "15", **DISK_ENV, **self.extra_env}
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
        log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service", "--host", "127.0.0.1", "--port", str(self.port),
             "--data-dir", str(self.data_dir), "--workers", str(self.workers)],
            cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)
        log.close()
        self.client = httpx.Client(base_url=self.url, timeout=30.0)

        def ready():
            if self.proc.poll() is not None:
                raise AssertionError(f"service exited with {self.proc.returncode}:\n{self.log()}")
            try:
                r = self.client.get("/healthz")
            except httpx.TransportError:
                return False
            return r.status_code == 200 and r.json()["workers"].get("alive", 0) == self.workers

        wait_for(ready, timeout, 0.1, "the service to come up")
        return self

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-20000:]
        except OSError:
            return ""

    def stop(self, timeout: float = 30.0) -> int | None:
        """SIGTERM to the web process (a graceful stop), then SIGKILL to the group if needed."""
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.kill_group()
        self._reap_group()
        return self.proc.returncode

    def kill_group(self) -> None:
        """SIGKILL the web process and every worker at once (a crash / power cut)."""
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(30)
        self._reap_group()

    def _reap_group(self) -> None:
        # Workers die with the web process (PR_SET_PDEATHSIG); make sure, boundedly.
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            try:
                os.killpg(self.proc.pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    # -- HTTP helpers --------------------------------------------------------------------
    def submit(self, body: dict, **kw) -> dict:
        r = self.client.post("/v1/jobs", json=body, **kw)
        assert r.status_code == 202, r.text
        return r.json()

    def job(self, job_id: str) -> dict:
        r = self.client.get(f"/v1/jobs/{job_id}")
        assert r.status_code == 200, r.text
        return r.json()

    def wait_state(self, job_id: str, states: set[str] | str, timeout: float = 60.0) -> dict:
        states = {states} if isinstance(states, str) else set(states)
        try:
            return wait_for(lambda: (j := self.job(job_id))["state"] in states and j, timeout, 0.05,
                            f"job {job_id} to reach {states}")
        except AssertionError as exc:
            raise AssertionError(f"{exc}; job: {self.job(job_id)}\n--- service log ---\n{self.log()}") from None

    def wait_frames(self, job_id: str, n: int, timeout: float = 60.0) -> dict:
        def enough():
            r = self.client.get(f"/v1/jobs/{job_id}/results").json()
            return r["frames"] >= n and r
        return wait_for(enough, timeout, 0.05, f"{n} frames of job {job_id}")


@pytest.fixture(scope="session")
def warm_numba() -> None:
    """Compile the solver's kernels once (Numba's disk cache) before any worker needs them."""
    subprocess.run([sys.executable, "-m", "service.warmup"], cwd=REPO, check=True, timeout=900,
                   env={**os.environ, "NUMBA_NUM_THREADS": "1",
                        "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))})


@pytest.fixture
def make_server(tmp_path, warm_numba):
    """Factory: ``make_server(workers=2, env={...}, name="svc")`` -> a started Server."""
    servers: list[Server] = []

    def make(workers: int = 2, env: dict[str, str] | None = None, name: str = "data", start: bool = True) -> Server:
        s = Server(tmp_path / name, workers=workers, env=env)
        servers.append(s)
        return s.start() if start else s

    yield make
    for s in servers:
        s.stop()


@pytest.fixture(scope="session")
def shared_server(tmp_path_factory, warm_numba):
    """One service with 2 workers for the tests that do not stop or kill anything."""
    s = Server(tmp_path_factory.mktemp("shared") / "data", workers=2,
               env={"FPMFLOW_JOB_FUNCTION": "tests.service.fake_jobs:dispatch",
                    "FPMFLOW_CANCEL_GRACE_S": "3"})
    s.start()
    yield s
    s.stop()
