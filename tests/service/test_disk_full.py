"""A full disk, for real: the data dir of a real service on a small tmpfs.

What must hold (issue 10, "Full disk"): a job that meets the full disk ends as failed "no space
left on device" and keeps its frames; the supervisor, the store and DELETE keep working, so
space can be freed through the API; /healthz reports the free space and the service refuses
new jobs (507) below FPMFLOW_MIN_FREE_BYTES. Skipped where tmpfs cannot be mounted.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import signal
import threading
import time
from pathlib import Path

import h5py
import pytest

import fpm_core
from service.disk import Ballast, is_disk_full
from service.executor import LocalProcessExecutor
from service.settings import Settings
from service.store import Store, StoreFull

from .conftest import HANG_CASE_NAME, LONG, TINY, Server, wait_for

DISK_MIB = 16
MIN_FREE = 6 * 2**20
RESERVE = 2 * 2**20
ENV = {"FPMFLOW_MIN_FREE_BYTES": str(MIN_FREE), "FPMFLOW_RESERVE_BYTES": str(RESERVE),
       "NUMBA_NUM_THREADS": "1"}


def filling_case() -> dict:
    """poiseuille at 220 particles with a frame every 5 steps: ~30 kB of VTU + HDF5 per frame,
    ~1 950 frames (~60 MB) planned, far more than the disk holds."""
    spec = json.loads(fpm_core.preset("poiseuille", resolution=20, t_end=1.0).model_dump_json())
    spec["output"]["every"] = 5
    spec["time"]["t_end"] = 0.975
    return {"case": spec}


def fill(path: Path) -> None:
    """Take every free byte of the disk holding ``path`` (appending to it)."""
    with open(path, "ab", buffering=0) as f:
        for chunk in (2**20, 2**16, 2**12, 2**9):
            try:
                while True:
                    f.write(b"\0" * chunk)
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
                continue


def insufficient_storage(r) -> dict:
    assert r.status_code == 507, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["type"] == "/problems/insufficient-storage" and "no space left on device" in body["detail"]
    return body


def _chained(outer: BaseException, inner: BaseException) -> BaseException:
    try:
        try:
            raise inner
        except BaseException:
            raise outer
    except BaseException as exc:
        return exc


H5_CLOSE = RuntimeError("Can't decrement id ref count (file write failed: time = Thu Dec 17 14:34:09 2026, filename = "
                        "'results.vtkhdf', file descriptor = 9, errno = 28, error message = 'No space left on device')")


@pytest.mark.parametrize("exc, full", [
    (OSError(errno.ENOSPC, "No space left on device"), True),
    (OSError(errno.EDQUOT, "Disk quota exceeded"), True),
    (H5_CLOSE, True),  # h5py, as logged by a worker on a full disk
    (_chained(ValueError("solver stopped"), OSError(errno.ENOSPC, "x")), True),
    (StoreFull(), True),
    (OSError(errno.EACCES, "Permission denied"), False),
    (RuntimeError("Can't decrement id ref count (errno = 2, error message = 'No such file')"), False),
    (ValueError("density diverged"), False),
])
def test_what_counts_as_a_full_disk(exc, full):
    assert is_disk_full(exc) is full


@pytest.fixture
def disk_server(small_disk, tmp_path):
    """A one-worker service whose data dir is a DISK_MIB tmpfs (its log stays off that disk)."""
    server = Server(small_disk(DISK_MIB) / "data", workers=1, env=ENV)
    server.log_path = tmp_path / "service.log"
    yield server
    server.stop()  # before small_disk unmounts


def test_the_reserve_must_fit_under_the_threshold(tmp_path):
    with pytest.raises(ValueError, match="min_free_bytes .* must be at least reserve_bytes"):
        Settings(data_dir=tmp_path, min_free_bytes=2**20, reserve_bytes=2**21)


def test_store_writes_on_a_full_disk_by_releasing_the_ballast(small_disk):
    """SQLite reports SQLITE_FULL for a write that needs new pages on a full disk; with the ballast
    released (on_full) the same write succeeds."""
    disk = small_disk(4)
    ballast = Ballast(disk, 2**20)
    assert ballast.restore() and ballast.present()
    bare, guarded = Store(disk / "jobs.sqlite"), Store(disk / "jobs.sqlite", on_full=ballast.release)
    bare.init()
    fill(disk / "filler")
    big = json.dumps({"pad": "x" * 200_000})  # new pages: cannot fit in the WAL already there
    job = dict(name="big", source={}, spec_json=big, particles=1, n_steps=1, planned_frames=1, t_end=1.0)
    with pytest.raises(StoreFull):
        bare.create(job_id="a" * 32, **job)
    assert ballast.present()
    created, _ = guarded.create(job_id="b" * 32, **job)
    assert created.state == "queued" and not ballast.present()
    assert bare.get("b" * 32) is not None and bare.get("a" * 32) is None
    assert not ballast.restore()  # less than twice its size free: it stays released
    (disk / "filler").unlink()
    assert ballast.restore() and ballast.present()
    bare.close()
    guarded.close()


def test_a_job_that_fills_the_disk(disk_server, tmp_path):
    """The job stops as failed "no space left on device" with its frames readable; healthz says so
    and POST is refused (507); DELETE frees the space and a new job runs."""
    s = disk_server.start()
    t0 = time.monotonic()
    health = s.client.get("/healthz").json()["disk"]
    assert health["ballast"] and health["accepting_jobs"] and health["min_free_bytes"] == MIN_FREE
    assert health["total_bytes"] == DISK_MIB * 2**20

    job = s.submit(filling_case())
    end = s.wait_state(job["id"], {"failed", "succeeded", "cancelled"}, timeout=45)
    assert end["state"] == "failed" and end["error"].startswith("no space left on device"), end
    assert end["frames"] >= 20, end

    listing = s.client.get(f"/v1/jobs/{job['id']}/results").json()
    vtu = [a for a in listing["artifacts"] if a["name"].startswith("frames/")]
    assert len(vtu) >= end["frames"]  # every frame the job reported is there, complete
    for k in (0, len(vtu) - 1):
        r = s.client.get(f"/v1/jobs/{job['id']}/results/frames/{k}.vtu")
        assert r.status_code == 200 and r.content.rstrip().endswith(b"</VTKFile>")
    r = s.client.get(f"/v1/jobs/{job['id']}/results/results.vtkhdf")
    assert r.status_code == 200
    h5 = tmp_path / "results.vtkhdf"  # off the small disk
    h5.write_bytes(r.content)
    result = fpm_core.Result.open(h5)
    assert result.n_frames >= len(vtu) and result.metadata["status"] == "stopped"
    assert result.frame(-1)["density"].shape == (220,)
    with h5py.File(h5, "r", locking=False) as f:
        assert f["VTKHDF/Steps"].attrs["NSteps"] == result.n_frames

    r = s.client.get("/healthz")
    assert r.status_code == 200  # the service still serves results and deletes
    health = r.json()
    assert health["status"] == "degraded" and not health["disk"]["accepting_jobs"]
    assert health["disk"]["free_bytes"] < MIN_FREE
    body = insufficient_storage(s.client.post("/v1/jobs", json=TINY))
    assert body["free_bytes"] < body["min_free_bytes"] == MIN_FREE
    assert s.client.get("/problems/insufficient-storage").json()["title"] == "No space left on device"
    paths = s.client.get("/openapi.json").json()["paths"]
    for path, method in (("/v1/jobs", "post"), ("/v1/jobs/{job_id}", "delete"),
                         ("/v1/jobs/{job_id}/cancel", "post"), ("/v1/jobs/{job_id}/results/vtu.zip", "get")):
        assert "507" in paths[path][method]["responses"], (method, path)

    assert s.client.delete(f"/v1/jobs/{job['id']}").status_code == 204
    health = wait_for(lambda: (h := s.client.get("/healthz").json())["disk"]["ballast"] and h, 10,
                      what="the ballast in place")
    assert health["status"] == "ok" and health["disk"]["free_bytes"] > MIN_FREE
    tiny = s.submit(TINY)
    assert s.wait_state(tiny["id"], {"succeeded", "failed"}, timeout=30)["state"] == "succeeded"
    assert "Traceback" not in s.log(), s.log()
    assert time.monotonic() - t0 < 60


def test_a_disk_filled_by_something_else(disk_server):
    """Another process takes every free byte while a job runs: the job fails "no space left on
    device", a queued job waits (not failed), cancel, DELETE and the supervisor keep working,
    vtu.zip is a 507 rather than a 500, and once the filler is gone jobs run again."""
    s = disk_server.start()
    filler = Path(s.data_dir).parent / "filler"
    running = s.submit(LONG)
    s.wait_frames(running["id"], 2, timeout=30)
    queued = s.submit(TINY)
    fill(filler)

    end = s.wait_state(running["id"], {"failed", "succeeded", "cancelled"}, timeout=20)
    assert end["state"] == "failed" and end["error"].startswith("no space left on device"), end
    assert end["frames"] >= 2
    assert s.client.get(f"/v1/jobs/{running['id']}/results/frames/1.vtu").status_code == 200
    time.sleep(1.5)  # the idle worker polls: it must leave the job queued on a full disk
    assert s.job(queued["id"])["state"] == "queued"
    health = s.client.get("/healthz").json()
    assert health["workers"]["alive"] == 1 and not health["disk"]["accepting_jobs"]

    fill(filler)  # whatever the ballast or the job's headroom gave back
    r = s.client.post(f"/v1/jobs/{queued['id']}/cancel", json={})
    assert r.status_code == 200 and r.json()["state"] == "cancelled", r.text
    fill(filler)
    insufficient_storage(s.client.get(f"/v1/jobs/{running['id']}/results/vtu.zip"))
    insufficient_storage(s.client.post("/v1/jobs", json=TINY))

    fill(filler)
    for job_id in (running["id"], queued["id"]):
        assert s.client.delete(f"/v1/jobs/{job_id}").status_code == 204
        assert s.client.get(f"/v1/jobs/{job_id}").status_code == 404

    filler.unlink()
    wait_for(lambda: s.client.get("/healthz").json()["disk"]["ballast"], 10, what="the ballast restored")
    tiny = s.submit(TINY)
    assert s.wait_state(tiny["id"], {"succeeded", "failed"}, timeout=30)["state"] == "succeeded"
    assert s.log().count("Traceback") == 0, s.log()


class _FullStore(Store):
    """The supervisor's store write fails, as on a full disk, while ``full`` is set."""

    full = threading.Event()

    def requeue(self, *args, **kwargs):
        if self.full.is_set():
            raise StoreFull()
        return super().requeue(*args, **kwargs)


def test_the_supervisor_respawns_while_the_store_cannot_record(tmp_path, caplog):
    """A worker dies while the store cannot write: a new worker starts anyway, the failure is
    logged once (not every 50 ms round), and the death is recorded (the job requeued, to resume
    from its checkpoint) as soon as the store can."""
    settings = Settings(data_dir=tmp_path / "data", workers=1, job_function="tests.service.fake_jobs:dispatch",
                        supervise_interval_s=0.05, min_free_bytes=32 * 2**20, reserve_bytes=2**20)
    settings.jobs_dir.mkdir(parents=True)
    store = _FullStore(settings.db_path)
    store.init()
    spec = fpm_core.preset("poiseuille", resolution=10, t_end=0.002).model_copy(update={"name": HANG_CASE_NAME})
    job, _ = store.create(job_id="c" * 32, name=HANG_CASE_NAME, source={}, spec_json=spec.model_dump_json(),
                          particles=60, n_steps=20, planned_frames=2, t_end=0.002)
    executor = LocalProcessExecutor(settings, store)
    caplog.set_level(logging.INFO, logger="fpmflow.executor")
    executor.start()
    try:
        running = wait_for(lambda: (j := store.get(job.id)).state == "running" and j, 60, what="the hang job")
        _FullStore.full.set()
        os.kill(running.worker_pid, signal.SIGKILL)
        wait_for(lambda: (w := executor.health()["workers"]) and w[0]["alive"] and w[0]["pid"] != running.worker_pid,
                 30, what="a new worker")
        time.sleep(1.0)  # ~20 supervisor rounds, each failing to record the death
        assert store.get(job.id).state == "running"
        failures = [r for r in caplog.records if "_record_deaths" in r.getMessage()]
        assert len(failures) == 1 and failures[0].exc_info is not None, [r.getMessage() for r in failures]
        _FullStore.full.clear()
        requeued = wait_for(lambda: [h for h in store.get(job.id).history if h["state"] == "queued" and h["reason"]],
                            5, what="the death recorded (the job back in the queue)")
        assert "SIGKILL" in requeued[0]["reason"] and str(running.worker_pid) in requeued[0]["reason"]
        assert any("_record_deaths works again" in r.getMessage() for r in caplog.records)
    finally:
        _FullStore.full.clear()
        executor.shutdown()
        store.close()
