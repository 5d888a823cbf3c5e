"""A worker SIGKILLed mid-job: the job goes back to the queue within seconds, continues from its
checkpoint on the next free worker and ends with the frames of an uninterrupted run; the other
running job is untouched, a new worker takes over, and a job that keeps losing its worker fails
after ``max_attempts`` with every reason."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from .conftest import LONG, RESUMABLE_FRAMES, TINY, assert_same_results, resumable, wait_for


def worker_of(client, job_id: str) -> dict:
    def find():
        for w in client.get("/healthz").json()["workers"]["workers"]:
            if w["job"] == job_id:
                return w
        return None
    return wait_for(find, 30, what=f"the worker of {job_id}")


def test_sigkill_of_a_worker_mid_job_resumes_from_the_checkpoint(make_server, tmp_path: Path):
    srv = make_server(workers=2)
    c = srv.client
    victim = srv.submit(resumable())
    bystander = srv.submit(LONG)
    srv.wait_state(victim["id"], "running")
    srv.wait_state(bystander["id"], "running")
    srv.wait_frames(victim["id"], 8)  # past the checkpoint at step 500 (frame 5)
    w = worker_of(c, victim["id"])

    os.kill(w["pid"], signal.SIGKILL)
    t0 = time.monotonic()

    def requeued():
        return next((h for h in srv.job(victim["id"])["history"] if h["state"] == "queued" and h["attempt"] == 1),
                    None)

    entry = wait_for(requeued, 10, 0.02, what="the job back in the queue")
    assert time.monotonic() - t0 < 5
    assert "SIGKILL" in entry["reason"] and str(w["pid"]) in entry["reason"], entry

    # The bystander still holds the other worker: cancel it, and the victim goes on there.
    assert srv.job(bystander["id"])["state"] == "running"
    assert c.post(f"/v1/jobs/{bystander['id']}/cancel", json={}).status_code == 202
    srv.wait_state(bystander["id"], "cancelled", timeout=10)
    done = srv.wait_state(victim["id"], "succeeded", timeout=120)
    assert done["attempts"] == 2 and done["error"] is None
    states = [(h["state"], h["attempt"]) for h in done["history"]]
    assert states == [("queued", 0), ("running", 1), ("queued", 1), ("running", 2), ("succeeded", 2)], states
    assert "SIGKILL" in done["history"][2]["reason"]
    assert done["history"][1]["worker"] == w["id"] != done["history"][3]["worker"]

    reference = srv.wait_state(srv.submit(resumable())["id"], "succeeded", timeout=120)
    assert assert_same_results(srv, victim["id"], reference["id"], tmp_path) == RESUMABLE_FRAMES
    listing = c.get(f"/v1/jobs/{victim['id']}/results").json()
    assert listing["frames"] == RESUMABLE_FRAMES
    assert c.get(f"/v1/jobs/{victim['id']}/results/frames/50.vtu").status_code == 200

    # A replacement worker came up, and new jobs run.
    health = wait_for(lambda: (h := c.get("/healthz").json())["workers"]["alive"] == 2 and h, 30,
                      what="a replacement worker")
    assert w["pid"] not in {x["pid"] for x in health["workers"]["workers"]}
    fresh = [srv.submit(TINY)["id"] for _ in range(3)]
    for jid in fresh:
        assert srv.wait_state(jid, "succeeded")["attempts"] == 1


def test_a_job_that_keeps_losing_its_worker_fails_with_every_reason(make_server):
    srv = make_server(workers=1, env={"FPMFLOW_MAX_ATTEMPTS": "2"})
    job = srv.submit(LONG)
    pids = []
    for attempt in (1, 2):
        srv.wait_state(job["id"], "running", timeout=30)
        w = worker_of(srv.client, job["id"])
        pids.append(w["pid"])
        os.kill(w["pid"], signal.SIGKILL)
        if attempt == 1:
            wait_for(lambda: srv.job(job["id"])["state"] != "running", 10, what="the job requeued")
    failed = srv.wait_state(job["id"], "failed", timeout=10)
    assert failed["attempts"] == 2
    assert failed["error"].startswith("gave up after 2 attempts (max_attempts 2): "), failed["error"]
    assert all(str(pid) in failed["error"] for pid in pids), failed["error"]
    assert [h["state"] for h in failed["history"]] == ["queued", "running", "queued", "running", "failed"]
