"""``fpmflow serve`` itself (the README's command, the console script) on an empty Numba cache.

The service compiles the solver's kernels in its workers before they take jobs and says so
(``phase: "compiling"`` in /healthz and in a queued job); with two workers on this machine each
runs on cores // 2 threads, which once failed every job ("Cannot set NUMBA_NUM_THREADS ...")
because the console script imports numba before the worker could set the variable.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import httpx

from .conftest import TINY, free_port, wait_for


def test_fpmflow_serve_with_an_empty_numba_cache(tmp_path):
    fpmflow = Path(sys.executable).parent / "fpmflow"
    assert fpmflow.exists(), "the fpmflow console script is installed with the package"
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    port = free_port()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONUNBUFFERED": "1"}
    env.pop("NUMBA_NUM_THREADS", None)
    log_path = tmp_path / "serve.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([str(fpmflow), "serve", "--port", str(port), "--data-dir", str(tmp_path / "data"),
                                 "--workers", "2"], cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0)
    try:
        def up():
            assert proc.poll() is None, log_path.read_text()
            try:
                return client.get("/healthz").json()
            except httpx.TransportError:
                return None

        health = wait_for(up, 60, 0.1, "fpmflow serve to answer")
        assert health["phase"] == "compiling", health  # an empty cache: minutes of compiling ahead
        job = client.post("/v1/jobs", json=TINY).json()
        assert job["state"] == "queued" and job["phase"] == "compiling", job

        done = wait_for(lambda: (j := client.get(f"/v1/jobs/{job['id']}").json())["state"]
                        in {"succeeded", "failed", "cancelled"} and j, 1200, 0.5, "the job to end")
        assert done["state"] == "succeeded", (done, log_path.read_text()[-5000:])
        assert client.get("/healthz").json()["phase"] == "ready"
        assert any(cache.rglob("*.nbi")), "the kernels were cached in NUMBA_CACHE_DIR"
        assert "NUMBA_NUM_THREADS" not in log_path.read_text()
        # a second job on compiled workers starts at once and reports a sane ETA
        second = client.post("/v1/jobs", json={"preset": "poiseuille", "params": {"resolution": 10, "t_end": 5.0}})
        sid = second.json()["id"]
        running = wait_for(lambda: (j := client.get(f"/v1/jobs/{sid}").json())["eta_s"] is not None and j, 60, 0.05,
                           "an ETA")
        assert running["eta_s"] < 600, running
    finally:
        client.close()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
