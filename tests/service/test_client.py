"""The Python client (fpmflow_client) and its CLI against the real service."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import CLIENTS, LONG, REPO, TINY, Server

fc = pytest.importorskip("fpmflow_client")
from fpmflow_client import cli  # noqa: E402


@pytest.fixture
def client(shared_server: Server):
    with fc.Client(shared_server.url) as c:
        yield c


def test_submit_wait_download(client, tmp_path: Path, capsys):
    job = client.submit("poiseuille", {"resolution": 10, "t_end": 0.05})
    assert isinstance(job, fc.Job) and job.state in ("queued", "running")
    done = client.wait(job.id, progress=True, timeout=60)
    assert done.succeeded and done.progress == 1.0 and done.frames == 6
    err = capsys.readouterr().err
    assert "100.0%" in err and "succeeded" in err and job.id in err  # the full id, which every command takes
    out = client.download(job.id, tmp_path / "out")
    assert (out / "results.vtkhdf").stat().st_size > 0
    assert sorted(p.name for p in (out / "frames").iterdir()) == [f"{k}.vtu" for k in range(6)]
    sizes = {a.name: a.size for a in client.results(job.id)}
    assert (out / "results.vtkhdf").stat().st_size == sizes["results.vtkhdf"]
    assert (out / "frames" / "5.vtu").stat().st_size == sizes["frames/5.vtu"]
    assert b"frames/5.vtu" in (out / "results.pvd").read_bytes()
    assert not list(out.glob("*.part")) and not (out / ".vtu.zip").exists()


def test_submit_forms(client, tmp_path: Path):
    spec = client.preset("poiseuille", resolution=10, t_end=0.002)
    path = tmp_path / "case.json"
    path.write_text(json.dumps(spec))
    body = tmp_path / "body.json"
    body.write_text(json.dumps(TINY))
    jobs = [client.submit(spec), client.submit({"case": spec}), client.submit(str(path)), client.submit(path),
            client.submit(str(body)), client.submit(TINY)]
    for j in jobs:
        assert client.wait(j.id, timeout=60, check=True).succeeded
    assert jobs[0].source == {"case": spec["name"]} and jobs[-1].source["preset"] == "poiseuille"
    assert "poiseuille" in client.presets()


def test_idempotency_key(client):
    a = client.submit(TINY, idempotency_key="client-key-1")
    b = client.submit(TINY, idempotency_key="client-key-1")
    assert a.id == b.id
    with pytest.raises(fc.IdempotencyKeyReused):
        client.submit("couette", {"resolution": 10, "t_end": 0.002}, idempotency_key="client-key-1")
    client.wait(a.id, timeout=60)


def test_typed_errors(client, shared_server: Server):
    spec = client.preset("poiseuille", resolution=10, t_end=0.002)
    spec["time"]["t_end"] = -1
    spec["fluid"]["viscosity"] = 1
    with pytest.raises(fc.ValidationFailed) as e:
        client.submit(spec)
    assert {x.path for x in e.value.errors} == {"case.time.t_end", "case.fluid.viscosity"}
    assert e.value.status == 422 and "case.time.t_end" in str(e.value)
    with pytest.raises(fc.LimitExceeded) as e:
        client.submit("poiseuille", {"resolution": 1000})
    assert "FPMFLOW_MAX_PARTICLES" in e.value.detail
    with pytest.raises(fc.ValidationFailed):
        client.submit("no-such-preset")
    with pytest.raises(fc.NotFound):
        client.get("0" * 32)
    with pytest.raises(fc.PayloadTooLarge):
        client.submit({"preset": "poiseuille", "params": {"pad": "x" * 2_000_000}})
    done = client.submit(TINY)
    client.wait(done.id, timeout=60)
    with pytest.raises(fc.Conflict):
        client.cancel(done.id)
    with pytest.raises(fc.ConnectionFailed):
        fc.Client("http://127.0.0.1:9", retries=0).get(done.id)
    assert isinstance(e.value, fc.ApiError) and isinstance(e.value, fc.FpmflowError)


def test_cancel_wait_timeout_and_check(client):
    job = client.submit(LONG["preset"], LONG["params"])
    with pytest.raises(fc.WaitTimeout):
        client.wait(job.id, timeout=1.0)
    assert client.cancel(job.id).cancel_requested
    with pytest.raises(fc.JobCancelled) as e:
        client.wait(job.id, timeout=30, check=True)
    assert e.value.job.state == "cancelled"
    partial = client.results(job.id)
    assert any(a.name == "frames/0.vtu" for a in partial)


def test_list_and_iterate(client):
    ids = [client.submit(TINY).id for _ in range(3)]
    page = client.list(limit=2)
    assert len(page.items) == 2 and page.next and page.next_after == page.items[-1].id
    seen = [j.id for j in client.iter_jobs(page_size=7)]
    assert [i for i in seen if i in ids] == ids[::-1] and len(seen) == len(set(seen))
    for i in ids:
        client.wait(i, timeout=60)


def _cli(capsys, *args) -> tuple[int, str, str]:
    code = cli.main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli(shared_server: Server, tmp_path: Path, capsys):
    url = ["--url", shared_server.url]
    code, out, err = _cli(capsys, *url, "submit", "poiseuille", "-p", "resolution=10", "-p", "t_end=0.002",
                          "--wait", "--download", str(tmp_path / "r"))
    assert code == 0, err
    job_id = out.strip()
    assert len(job_id) == 32 and "succeeded" in err
    assert (tmp_path / "r" / "results.vtkhdf").is_file() and (tmp_path / "r" / "results.pvd").is_file()

    code, out, _ = _cli(capsys, *url, "status", job_id)
    assert code == 0 and "succeeded" in out and job_id in out
    code, out, _ = _cli(capsys, *url, "status", job_id, "--json")
    assert json.loads(out)["id"] == job_id
    code, out, _ = _cli(capsys, *url, "list", "--limit", "5")
    assert code == 0 and job_id in out and "STATE" in out
    code, out, _ = _cli(capsys, *url, "results", job_id)
    assert code == 0 and "results.vtkhdf" in out
    code, _, err = _cli(capsys, *url, "cancel", job_id)
    assert code == 2 and "409" in err

    bad = tmp_path / "bad.json"
    spec = shared_server.client.get("/v1/presets/poiseuille").json()
    spec["geometry"]["fluid"][0]["counts"] = [0, 4]
    bad.write_text(json.dumps(spec))
    code, _, err = _cli(capsys, *url, "submit", str(bad))
    assert code == 2 and "case.geometry.fluid.0.counts.0" in err

    code, out, _ = _cli(capsys, *url, "submit", LONG["preset"],
                        *[a for k, v in LONG["params"].items() for a in ("-p", f"{k}={v}")])
    long_id = out.strip()
    code, out, _ = _cli(capsys, *url, "cancel", long_id)
    assert code == 0
    code, _, err = _cli(capsys, *url, "wait", long_id, "-q")
    assert code == 1 and "cancelled" in err

    code, _, err = _cli(capsys, "--url", "http://127.0.0.1:9", "status", job_id)
    assert code == 3 and "cannot reach" in err and "fpmflow serve" in err and "--url" in err and "FPMFLOW_URL" in err


def test_cli_download_of_an_unfinished_job_names_the_flag(shared_server: Server, tmp_path: Path, capsys):
    job_id = shared_server.submit(LONG)["id"]
    try:
        code, _, err = _cli(capsys, "--url", shared_server.url, "download", job_id, str(tmp_path))
        assert code == 2 and "--partial" in err and "partial=True" not in err and f"wait {job_id}" in err
    finally:
        shared_server.client.post(f"/v1/jobs/{job_id}/cancel", json={})


def test_cli_into_a_closed_pipe_ends_quietly(shared_server: Server):
    env = {**os.environ, "PYTHONPATH": str(CLIENTS), "FPMFLOW_URL": shared_server.url}
    read, write = os.pipe()
    os.close(read)  # `| head` that has already exited: the first write meets EPIPE
    try:
        r = subprocess.run([sys.executable, "-m", "fpmflow_client", "list", "--limit", "5"], env=env, cwd="/",
                           stdout=write, stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write)
    assert (r.returncode, r.stderr) == (141, "")


def test_cli_entry_point_and_no_solver_imports(shared_server: Server):
    env = {**os.environ, "PYTHONPATH": str(CLIENTS), "FPMFLOW_URL": shared_server.url}
    r = subprocess.run([sys.executable, "-m", "fpmflow_client", "list", "--limit", "1"], env=env, cwd="/",
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    probe = ("import sys, fpmflow_client, fpmflow_client.cli; "
             "heavy = [m for m in sys.modules if m.split('.')[0] in "
             "('fpm_core', 'service', 'numba', 'numpy', 'pydantic', 'fastapi', 'h5py')]; print(heavy)")
    r = subprocess.run([sys.executable, "-c", probe], env=env, cwd="/", capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "[]", (r.stdout, r.stderr)
    for path in (CLIENTS / "fpmflow_client").glob("*.py"):
        text = path.read_text()
        assert "fpm_core" not in text.replace("fpm_core.CaseSpec", "") and "import service" not in text, path
    assert (REPO / "clients" / "pyproject.toml").is_file()
