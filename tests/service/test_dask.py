"""The Dask executor against a real cluster: ``dask scheduler`` and two ``dask worker`` processes
on 127.0.0.1 (one thread each, no nanny), a service started with ``FPMFLOW_EXECUTOR=dask``.

Jobs run with progress in the store while they run, a study fans out, a cancel stops a running
task within seconds, a job running when the service stops continues after its restart, and a
worker SIGKILLed mid-job: the job continues from its checkpoint on the other worker and ends
with the frames of an uninterrupted run. The kill is the last test
(it takes a worker away from the module's cluster).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import (
    LONG,
    REPO,
    RESUMABLE_FRAMES,
    RESUMABLE_STEPS,
    TINY,
    assert_same_results,
    free_port,
    resumable,
    wait_for,
)

pytest.importorskip("distributed")

STUDY = {"study": {"cases": ["poiseuille"], "methods": ["fpm", "sph"], "channel_resolutions": [10]}}


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory, warm_numba):
    """A scheduler and two single-threaded workers; yields the scheduler address."""
    logs = tmp_path_factory.mktemp("dask")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1",
           "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    commands = [["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"]]
    commands += [["worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
                  "--name", f"w{k}"] for k in range(2)]
    procs = []
    try:
        for k, args in enumerate(commands):
            log = open(logs / f"{args[0]}{k}.log", "wb")
            procs.append(subprocess.Popen([str(Path(sys.executable).with_name("dask")), *args], cwd=REPO, env=env,
                                          stdout=log, stderr=subprocess.STDOUT, start_new_session=True))
            log.close()
            if k == 0:
                time.sleep(1.0)
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


@pytest.fixture(scope="module")
def dask_server(dask_cluster, tmp_path_factory, warm_numba):
    from .conftest import Server

    s = Server(tmp_path_factory.mktemp("dask-service") / "data", workers=2,
               env={"FPMFLOW_EXECUTOR": "dask", "FPMFLOW_SCHEDULER": dask_cluster, "FPMFLOW_CANCEL_GRACE_S": "5"})
    s.start()
    yield s
    s.stop()


def test_jobs_run_on_the_dask_workers_with_progress_in_the_store(dask_server):
    health = dask_server.client.get("/healthz").json()["workers"]
    assert health["executor"] == "dask" and health["alive"] == 2
    assert all(w["sees_data_dir"] for w in health["workers"]) and len(health["workers"]) == 2
    job = dask_server.submit(resumable())
    seen = wait_for(lambda: (j := dask_server.job(job["id"]))["state"] == "running" and j["frames"] >= 3 and j, 60,
                    what="progress of the running job in the store")
    assert 0 < seen["step"] < RESUMABLE_STEPS and seen["n_steps"] == RESUMABLE_STEPS and seen["eta_s"] is not None
    tiny = [dask_server.submit(TINY)["id"] for _ in range(4)]
    done = dask_server.wait_state(job["id"], "succeeded", timeout=120)
    assert done["frames"] == RESUMABLE_FRAMES and done["attempts"] == 1 and done["step"] == RESUMABLE_STEPS
    for jid in tiny:
        j = dask_server.wait_state(jid, "succeeded", timeout=60)
        assert j["frames"] == 2 and j["attempts"] == 1
    listing = dask_server.client.get(f"/v1/jobs/{job['id']}/results").json()
    assert listing["frames"] == RESUMABLE_FRAMES


def test_a_study_fans_out_and_writes_its_report(dask_server):
    job = dask_server.submit(STUDY)
    done = dask_server.wait_state(job["id"], "succeeded", timeout=120)
    assert done["step"] == 2 and done["n_steps"] == 2
    csv = dask_server.client.get(f"/v1/jobs/{job['id']}/results/results.csv")
    assert csv.status_code == 200
    rows = csv.text.strip().splitlines()
    assert rows[0].startswith("case,method,resolution") and [r.split(",")[:3] for r in rows[1:]] == [
        ["poiseuille", "fpm", "10"], ["poiseuille", "sph", "10"]]
    assert dask_server.client.get(f"/v1/jobs/{job['id']}/results/summary.md").status_code == 200


def test_cancel_stops_a_running_task_within_seconds(dask_server):
    job = dask_server.submit(LONG)
    dask_server.wait_frames(job["id"], 2)
    t0 = time.monotonic()
    assert dask_server.client.post(f"/v1/jobs/{job['id']}/cancel", json={}).status_code == 202
    cancelled = dask_server.wait_state(job["id"], "cancelled", timeout=10)
    assert time.monotonic() - t0 < 5
    assert cancelled["error"].startswith("cancelled by request at step"), cancelled
    # the worker is free again: a new job runs
    assert dask_server.wait_state(dask_server.submit(TINY)["id"], "succeeded", timeout=60)["attempts"] == 1


def test_a_job_running_when_the_service_stops_resumes_after_the_restart(dask_server, tmp_path):
    job = dask_server.submit(resumable())
    dask_server.wait_frames(job["id"], 8)  # past the checkpoint at step 500
    dask_server.stop()  # SIGTERM: the task is told to stop, the job goes back to the queue
    dask_server.start()
    done = dask_server.wait_state(job["id"], "succeeded", timeout=120)
    assert done["attempts"] == 2 and done["frames"] == RESUMABLE_FRAMES, done
    stopped = [h for h in done["history"] if h["state"] == "queued" and h["attempt"] == 1]
    assert len(stopped) == 1 and stopped[0]["reason"].startswith("interrupted by service shutdown at step"), stopped


def test_workers_that_see_another_data_dir_are_reported_and_get_no_job(dask_cluster, tmp_path):
    """The check file holds another token, as a data dir of the same path on an unshared disk would."""
    from service.dask_executor import CHECK_FILE, DaskExecutor
    from service.settings import load_settings
    from service.store import Store

    store = Store(tmp_path / "jobs.sqlite")
    store.init()
    executor = DaskExecutor(load_settings(data_dir=tmp_path, executor="dask", scheduler=dask_cluster), store)
    original = Path.write_text

    def foreign(path, text, *args, **kw):
        return original(path, "a token of another filesystem" if path.name == CHECK_FILE else text, *args, **kw)

    Path.write_text = foreign
    try:
        executor.start()
    finally:
        Path.write_text = original
    try:
        health = executor.health()
        assert health["alive"] == 0 and len(health["workers"]) == 2
        assert not any(w["sees_data_dir"] for w in health["workers"])
        job, _ = store.create(job_id="d" * 32, name="x", source={}, spec_json="{}", particles=1, n_steps=1,
                              planned_frames=1, t_end=1.0)
        executor.submit(job)
        time.sleep(2.0)
        assert store.get(job.id).state == "queued"  # no usable worker: nothing claimed
    finally:
        executor.shutdown()


def test_a_killed_dask_worker_means_the_job_resumes_on_the_other(dask_server, tmp_path):
    job = dask_server.submit(resumable())
    dask_server.wait_frames(job["id"], 8)  # past the checkpoint at step 500
    worker = wait_for(lambda: next((w for w in dask_server.client.get("/healthz").json()["workers"]["workers"]
                                    if w["job"] == job["id"]), None), 30, what="the job's worker")
    os.kill(worker["pid"], signal.SIGKILL)
    done = dask_server.wait_state(job["id"], "succeeded", timeout=120)
    assert done["attempts"] == 2, done
    lost = [h for h in done["history"] if h["state"] == "queued" and h["attempt"] == 1]
    assert len(lost) == 1 and lost[0]["reason"] == f"Dask worker {worker['address']} was lost while running the job"
    reference = dask_server.wait_state(dask_server.submit(resumable())["id"], "succeeded", timeout=120)
    assert assert_same_results(dask_server, job["id"], reference["id"], tmp_path) == RESUMABLE_FRAMES
