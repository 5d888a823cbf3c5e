"""Throughput of the job service: many small jobs and one study, local executor against Dask.

    python benchmarks/scaling.py [--jobs 100] [--workers 2]

Starts, one after the other on 127.0.0.1: (1) ``python -m service`` with ``--workers N`` local
worker processes; (2) ``dask scheduler`` + N ``dask worker --nthreads 1 --no-nanny`` and the
service with ``--executor dask``. Against each: submits ``--jobs`` tiny cases (poiseuille, 12
particles, 20 steps, 2 frames each) as fast as HTTP allows and times from the first submission
to the last job's ``succeeded``; then one study of 4 runs (poiseuille, fpm + sph, 10 and 12
across). Every worker runs one Numba thread. The Numba cache is warmed first (not timed).
Prints one table row per executor and workload. On a shared machine the numbers move with the
load of the others: run it twice.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
TINY = {"preset": "poiseuille", "params": {"resolution": 10, "t_end": 0.002}}
STUDY = {"study": {"cases": ["poiseuille"], "methods": ["fpm", "sph"], "channel_resolutions": [10, 12]}}
ENV = {**os.environ, "NUMBA_NUM_THREADS": "1", "FPMFLOW_NUMBA_THREADS": "1", "FPMFLOW_ACCESS_LOG": "false",
       "FPMFLOW_LOG_LEVEL": "warning",
       "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(command: list[str], log: Path) -> subprocess.Popen:
    with open(log, "wb") as out:
        return subprocess.Popen(command, cwd=REPO, env=ENV, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)


def stop(procs: list[subprocess.Popen]) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(10)


def wait_until(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            value = predicate()
        except httpx.TransportError:
            value = None
        if value:
            return value
        time.sleep(0.05)
    raise SystemExit(f"timed out waiting for {what}")


def measure(client: httpx.Client, jobs: int) -> list[tuple[str, float, str]]:
    rows = []
    t0 = time.perf_counter()
    ids = [client.post("/v1/jobs", json=TINY).json()["id"] for _ in range(jobs)]
    submitted = time.perf_counter() - t0
    for jid in ids:
        wait_until(lambda: client.get(f"/v1/jobs/{jid}").json()["state"] in ("succeeded", "failed"), 600, jid)
    wall = time.perf_counter() - t0
    states = [client.get(f"/v1/jobs/{jid}").json()["state"] for jid in ids]
    rows.append((f"{jobs} tiny jobs", wall, f"{jobs / wall:.1f} jobs/s; submitting took {submitted:.1f} s; "
                                            f"{states.count('succeeded')} succeeded"))
    t0 = time.perf_counter()
    jid = client.post("/v1/jobs", json=STUDY).json()["id"]
    job = wait_until(lambda: (j := client.get(f"/v1/jobs/{jid}").json())["state"] in ("succeeded", "failed") and j,
                     900, "the study")
    rows.append(("study, 4 runs", time.perf_counter() - t0, job["state"]))
    return rows


def service(data_dir: Path, workers: int, extra: list[str], log: Path) -> tuple[subprocess.Popen, httpx.Client]:
    port = free_port()
    proc = start([sys.executable, "-m", "service", "--host", "127.0.0.1", "--port", str(port), "--data-dir",
                  str(data_dir), "--workers", str(workers), *extra], log)
    client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60)
    wait_until(lambda: client.get("/healthz").json()["workers"].get("alive") == workers, 120, "the service")
    return proc, client


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    subprocess.run([sys.executable, "-m", "service.warmup"], cwd=REPO, env=ENV, check=True)
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        proc, client = service(tmp / "local", args.workers, [], tmp / "local.log")
        try:
            table += [("local", *row) for row in measure(client, args.jobs)]
        finally:
            client.close()
            stop([proc])

        port = free_port()
        dask = str(Path(sys.executable).with_name("dask"))
        procs = [start([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                       tmp / "scheduler.log")]
        try:
            time.sleep(1.0)
            procs += [start([dask, "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1", "--no-nanny",
                             "--no-dashboard", "--host", "127.0.0.1"], tmp / f"worker{k}.log")
                      for k in range(args.workers)]
            proc, client = service(tmp / "dask", args.workers,
                                   ["--executor", "dask", "--scheduler", f"tcp://127.0.0.1:{port}"], tmp / "dask.log")
            procs.append(proc)
            table += [("dask", *row) for row in measure(client, args.jobs)]
            client.close()
        finally:
            stop(procs)
    print(f"\n| executor ({args.workers} workers) | workload | wall s | notes |\n|---|---|---|---|")
    for executor, workload, wall, note in table:
        print(f"| {executor} | {workload} | {wall:.1f} | {note} |")


if __name__ == "__main__":
    main()
