"""Stopping and starting the service loses nothing.

* Every job record and result file survives a restart (graceful or a crash).
* Queued jobs run after the restart, once.
* A job that was running goes back to ``queued`` ("interrupted by service shutdown" on a graceful
  stop, "interrupted by service restart" after a crash) and continues from its checkpoint after
  the restart: it ends with the frames of an uninterrupted run, in two attempts.
"""

from __future__ import annotations

import hashlib
import os
import signal

from .conftest import RESUMABLE_FRAMES, TINY, Server, assert_same_results, resumable, wait_for

FAKE = {"FPMFLOW_JOB_FUNCTION": "tests.service.fake_jobs:dispatch"}


def sha(server: Server, url: str) -> str:
    r = server.client.get(url)
    assert r.status_code == 200, r.text
    return hashlib.sha256(r.content).hexdigest()


def runs(server: Server) -> list[str]:
    log = server.data_dir / "runs.log"
    return log.read_text().split() if log.exists() else []


def assert_resumed(srv: Server, job_id: str, reason: str, tmp_path) -> None:
    """Two attempts, the first ended by ``reason``, the frames those of an uninterrupted run."""
    done = srv.wait_state(job_id, "succeeded", timeout=120)
    assert done["attempts"] == 2, done
    interrupted = [h for h in done["history"] if h["state"] == "queued" and h["attempt"] == 1]
    assert len(interrupted) == 1 and interrupted[0]["reason"].startswith(reason), done["history"]
    reference = srv.wait_state(srv.submit(resumable())["id"], "succeeded", timeout=120)
    assert assert_same_results(srv, job_id, reference["id"], tmp_path) == RESUMABLE_FRAMES


def test_graceful_restart_keeps_everything_and_resumes_the_running_job(make_server, tmp_path):
    srv = make_server(workers=1, env=FAKE)
    done = srv.wait_state(srv.submit(TINY)["id"], "succeeded")
    h5 = sha(srv, f"/v1/jobs/{done['id']}/results/results.vtkhdf")
    f1 = sha(srv, f"/v1/jobs/{done['id']}/results/frames/1.vtu")

    running = srv.submit(resumable())
    srv.wait_state(running["id"], "running")
    srv.wait_frames(running["id"], 8)  # past the checkpoint at step 500
    queued = [srv.submit(TINY)["id"] for _ in range(3)]  # the only worker is busy
    cancelled = srv.submit(TINY)["id"]
    r = srv.client.post(f"/v1/jobs/{cancelled}/cancel", json={})
    assert r.status_code == 200 and r.json()["state"] == "cancelled" and r.json()["started_at"] is None
    assert all(srv.job(j)["state"] == "queued" for j in queued)

    srv.stop()  # SIGTERM: the running job is interrupted at its next step batch
    srv.start()

    assert_resumed(srv, running["id"], "interrupted by service shutdown", tmp_path)
    for jid in queued:
        assert srv.wait_state(jid, "succeeded")["attempts"] == 1
    assert srv.job(cancelled)["state"] == "cancelled" and srv.job(cancelled)["attempts"] == 0
    assert sha(srv, f"/v1/jobs/{done['id']}/results/results.vtkhdf") == h5
    assert sha(srv, f"/v1/jobs/{done['id']}/results/frames/1.vtu") == f1
    log = runs(srv)
    assert log.count(running["id"]) == 2 and cancelled not in log
    assert all(log.count(jid) == 1 for jid in [done["id"], *queued])


def test_crash_of_the_web_process_resumes_the_running_job_after_restart(make_server, tmp_path):
    srv = make_server(workers=1, env=FAKE)
    running = srv.submit(resumable())
    srv.wait_state(running["id"], "running")
    srv.wait_frames(running["id"], 8)
    queued = srv.submit(TINY)["id"]
    worker_pid = srv.client.get("/healthz").json()["workers"]["workers"][0]["pid"]

    os.kill(srv.proc.pid, signal.SIGKILL)  # the web process only: its worker must not live on
    srv.proc.wait(10)

    def gone(pid):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        with open(f"/proc/{pid}/stat") as f:  # a zombie waiting for its reaper counts as gone
            return f.read().split(")")[-1].split()[0] == "Z"

    wait_for(lambda: gone(worker_pid), 10, what="the orphaned worker to die")
    srv.start()

    assert_resumed(srv, running["id"], "interrupted by service restart", tmp_path)
    assert srv.wait_state(queued, "succeeded")["attempts"] == 1
    log = runs(srv)
    assert log.count(running["id"]) == 2 and log.count(queued) == 1


def test_a_second_service_on_the_same_data_dir_is_refused(make_server):
    srv = make_server(workers=1)
    other = Server(srv.data_dir, workers=1)
    try:
        other.start(timeout=30)
    except AssertionError as exc:
        assert "another fpmflow service" in str(exc)
    else:
        raise AssertionError("a second service started on the same data dir")
    finally:
        other.stop()
    assert srv.client.get("/healthz").status_code == 200
