"""The web layer works with any :class:`service.executor.Executor` (here a fake that runs
nothing), and an unexpected exception is still a problem+json 500 (uvicorn in a thread,
real HTTP on 127.0.0.1)."""

from __future__ import annotations

import threading
import time

import httpx
import pytest

from service.app import create_app
from service.executor import Executor, ProgressSnapshot
from service.settings import Settings

from .conftest import TINY, free_port, wait_for


class RecordingExecutor(Executor):
    def __init__(self, settings, store):
        self.store = store
        self.calls: list[tuple[str, str]] = []
        self.broken = False

    def start(self):
        self.calls.append(("start", ""))

    def shutdown(self):
        self.calls.append(("shutdown", ""))

    def submit(self, job):
        self.calls.append(("submit", job.id))

    def cancel(self, job):
        self.calls.append(("cancel", job.id))

    def progress(self, job_id):
        job = self.store.get(job_id)
        return None if job is None else ProgressSnapshot.of(job)

    def health(self):
        if self.broken:
            raise RuntimeError("secret internal detail")
        return {"alive": 0}


@pytest.fixture
def app_server(tmp_path):
    import uvicorn

    holder = {}

    def factory(settings, store):
        holder["ex"] = RecordingExecutor(settings, store)
        return holder["ex"]

    settings = Settings(data_dir=tmp_path / "data", workers=0, access_log=False, log_level="warning",
                        min_free_bytes=32 * 2**20, reserve_bytes=2**20)  # as DISK_ENV
    app = create_app(settings, executor_factory=factory)
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started, 30, what="uvicorn to start")
    with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as client:
        yield client, holder["ex"], settings
    server.should_exit = True
    thread.join(15)


def test_a_custom_executor_gets_submit_and_cancel(app_server):
    client, ex, settings = app_server
    job = client.post("/v1/jobs", json=TINY).json()
    assert ("submit", job["id"]) in ex.calls
    assert ex.progress(job["id"]).state == "queued"
    # queued: the store cancels it at once, the executor is not bothered
    assert client.post(f"/v1/jobs/{job['id']}/cancel", json={}).json()["state"] == "cancelled"
    assert ("cancel", job["id"]) not in ex.calls
    # running (as a remote engine would record it): the executor is told
    other = client.post("/v1/jobs", json=TINY).json()
    claimed = ex.store.claim("remote-1", 0)
    assert claimed.id == other["id"]
    assert client.post(f"/v1/jobs/{other['id']}/cancel", json={}).status_code == 202
    assert ("cancel", other["id"]) in ex.calls
    assert ex.store.report_progress(other["id"], "remote-1", step=1, n_steps=20, t=1e-4, t_end=0.002,
                                    eta_s=None, wall_s=0.1, frames=1) == "cancel"
    assert ex.store.finish(other["id"], "remote-1", "cancelled", "cancelled by request")
    assert client.get(f"/v1/jobs/{other['id']}").json()["state"] == "cancelled"


def test_unexpected_errors_are_problem_json_500(app_server):
    client, ex, _ = app_server
    ex.broken = True
    r = client.get("/healthz")
    assert r.status_code == 500 and r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["type"] == "/problems/internal-error" and "secret" not in r.text
    ex.broken = False
    time.sleep(0.05)
    assert client.get("/healthz").status_code == 200
