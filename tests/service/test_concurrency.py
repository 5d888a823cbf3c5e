"""20 clients submit 100 small (real) jobs at once: 100 jobs, each run exactly once, all succeed."""

from __future__ import annotations

import threading
import time
from collections import Counter

import httpx

from .conftest import TINY, wait_for

CLIENTS, PER_CLIENT = 20, 5


def test_20_clients_100_jobs(make_server):
    srv = make_server(workers=2, env={"FPMFLOW_JOB_FUNCTION": "tests.service.fake_jobs:dispatch",
                                      "FPMFLOW_ACCESS_LOG": "false"})
    barrier = threading.Barrier(CLIENTS)
    ids: list[str] = []
    errors: list[str] = []
    lock = threading.Lock()

    def client(n: int) -> None:
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            barrier.wait(30)
            for k in range(PER_CLIENT):
                # a distinct body per job (resolution/t_end vary a little), no idempotency key
                body = {"preset": "poiseuille", "params": {**TINY["params"], "t_end": 0.002 + 1e-4 * (k % 3)}}
                try:
                    r = c.post("/v1/jobs", json=body)
                except httpx.HTTPError as exc:
                    errors.append(f"client {n}: {exc!r}")
                    continue
                with lock:
                    if r.status_code == 202:
                        ids.append(r.json()["id"])
                    else:
                        errors.append(f"client {n}: {r.status_code} {r.text}")

    threads = [threading.Thread(target=client, args=(n,)) for n in range(CLIENTS)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors, errors
    assert len(ids) == CLIENTS * PER_CLIENT == len(set(ids))
    submit_s = time.monotonic() - t0

    def all_done():
        counts = srv.client.get("/healthz").json()["jobs"]
        return counts["queued"] == counts["running"] == 0 and counts

    counts = wait_for(all_done, 180, 0.25, "100 jobs to finish")
    assert counts["succeeded"] == 100 and counts["failed"] == counts["cancelled"] == 0, counts
    jobs = []
    url = "/v1/jobs?limit=100"
    while url:
        page = srv.client.get(url).json()
        jobs += page["items"]
        url = page["next"]
    assert sorted(j["id"] for j in jobs) == sorted(ids)
    assert all(j["state"] == "succeeded" and j["attempts"] == 1 and j["frames"] == 2 for j in jobs)
    ran = Counter((srv.data_dir / "runs.log").read_text().split())
    assert set(ran) == set(ids) and set(ran.values()) == {1}, "a job ran twice or never"
    print(f"submitted 100 jobs in {submit_s:.1f} s")
