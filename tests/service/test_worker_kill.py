"""A worker SIGKILLed mid-job: the job fails with a reason within seconds, its earlier frames
stay downloadable, the other running job is untouched, and a new worker takes over."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from .conftest import LONG, TINY, wait_for


def worker_of(client, job_id: str) -> dict:
    def find():
        for w in client.get("/healthz").json()["workers"]["workers"]:
            if w["job"] == job_id:
                return w
        return None
    return wait_for(find, 30, what=f"the worker of {job_id}")


def test_sigkill_of_a_worker_mid_job(make_server, tmp_path: Path):
    srv = make_server(workers=2)
    c = srv.client
    victim = srv.submit(LONG)
    bystander = srv.submit(LONG)
    srv.wait_state(victim["id"], "running")
    srv.wait_state(bystander["id"], "running")
    srv.wait_frames(victim["id"], 3)
    w = worker_of(c, victim["id"])

    os.kill(w["pid"], signal.SIGKILL)
    t0 = time.monotonic()
    failed = srv.wait_state(victim["id"], "failed", timeout=10)
    assert time.monotonic() - t0 < 5
    assert "SIGKILL" in failed["error"] and str(w["pid"]) in failed["error"], failed
    assert failed["finished_at"] and failed["attempts"] == 1

    # Its frames written before the kill are still there and complete.
    listing = c.get(f"/v1/jobs/{victim['id']}/results").json()
    assert listing["frames"] >= 3
    for k in range(listing["frames"]):
        r = c.get(f"/v1/jobs/{victim['id']}/results/frames/{k}.vtu")
        assert r.status_code == 200 and r.content.rstrip().endswith(b"</VTKFile>")
    assert c.get(f"/v1/jobs/{victim['id']}/results/vtu.zip").status_code == 200
    h5 = c.get(f"/v1/jobs/{victim['id']}/results/results.vtkhdf")
    assert h5.status_code == 200
    (tmp_path / "results.vtkhdf").write_bytes(h5.content)
    import fpm_core

    assert fpm_core.Result.open(tmp_path).n_frames >= 3

    # The other job kept running on the other worker; a replacement worker came up.
    assert srv.job(bystander["id"])["state"] == "running"
    health = wait_for(lambda: (h := c.get("/healthz").json())["workers"]["alive"] == 2 and h, 30,
                      what="a replacement worker")
    assert w["pid"] not in {x["pid"] for x in health["workers"]["workers"]}

    # ... and the service goes on running new jobs, while the bystander still runs.
    fresh = [srv.submit(TINY)["id"] for _ in range(3)]
    for jid in fresh:
        assert srv.wait_state(jid, "succeeded")["attempts"] == 1
    assert srv.job(bystander["id"])["state"] == "running"
    assert c.post(f"/v1/jobs/{bystander['id']}/cancel", json={}).status_code == 202
    srv.wait_state(bystander["id"], "cancelled", timeout=10)
    assert srv.job(victim["id"])["state"] == "failed"  # a dead job stays dead: never re-run
