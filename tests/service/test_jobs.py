"""End to end against a real service running the real solver: submit, follow, list, cancel,
delete, download (HDF5 with Range, VTU frames, the ParaView zip)."""

from __future__ import annotations

import io
import json
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from .conftest import HANG_CASE_NAME, LONG, TINY, Server, wait_for


@pytest.fixture(scope="module")
def done_job(shared_server: Server) -> dict:
    job = shared_server.submit(TINY)
    return shared_server.wait_state(job["id"], "succeeded")


def runs_of(server: Server, job_id: str) -> int:
    log = server.data_dir / "runs.log"
    return log.read_text().split().count(job_id) if log.exists() else 0


def test_submit_returns_202_with_location(shared_server: Server):
    r = shared_server.client.post("/v1/jobs", json=TINY)
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}" == job["links"]["self"]
    assert job["state"] in ("queued", "running")
    assert job["n_steps"] == 20 and job["particles"] == 60 and job["t_end"] == pytest.approx(0.002)
    for key in ("id", "state", "progress", "step", "t", "t_end", "eta_s", "created_at", "started_at",
                "finished_at", "error", "links"):
        assert key in job
    shared_server.wait_state(job["id"], "succeeded")


def test_a_job_runs_to_success(shared_server: Server, done_job: dict):
    j = done_job
    assert j["progress"] == 1.0 and j["step"] == j["n_steps"] == 20
    assert j["t"] == pytest.approx(j["t_end"])
    assert j["frames"] == 2 and j["error"] is None and j["eta_s"] is None
    assert j["created_at"] <= j["started_at"] <= j["finished_at"]
    assert j["attempts"] == 1 and runs_of(shared_server, j["id"]) == 1
    assert j["source"] == {"preset": "poiseuille", "params": TINY["params"]}
    spec = shared_server.client.get(f"/v1/jobs/{j['id']}/spec").json()
    assert spec["time"]["t_end"] == pytest.approx(0.002)


def test_results_listing_matches_downloads(shared_server: Server, done_job: dict, tmp_path: Path):
    c, jid = shared_server.client, done_job["id"]
    listing = c.get(f"/v1/jobs/{jid}/results").json()
    assert listing["frames"] == 2 and listing["state"] == "succeeded"
    by_name = {a["name"]: a for a in listing["artifacts"]}
    assert {"results.vtkhdf", "frames/0.vtu", "frames/1.vtu", "results.pvd", "vtu.zip"} <= set(by_name)
    for name in ("results.vtkhdf", "frames/0.vtu", "frames/1.vtu"):
        r = c.get(by_name[name]["href"])
        assert r.status_code == 200
        assert len(r.content) == by_name[name]["size"] == int(r.headers["content-length"])
    assert by_name["frames/1.vtu"]["time"] == pytest.approx(0.002)

    # The HDF5 file opens with the solver's own reader and with VTK.
    h5 = c.get(f"/v1/jobs/{jid}/results/results.vtkhdf")
    assert h5.headers["content-type"] == "application/x-hdf5" and h5.content[:8] == b"\x89HDF\r\n\x1a\n"
    (tmp_path / "results.vtkhdf").write_bytes(h5.content)
    import fpm_core

    res = fpm_core.Result.open(tmp_path)
    assert res.n_frames == 2 and list(res.times) == pytest.approx([0.0, 0.002])
    vtk = pytest.importorskip("vtk")
    reader = vtk.vtkHDFReader()
    reader.SetFileName(str(tmp_path / "results.vtkhdf"))
    reader.UpdateInformation()
    assert reader.GetNumberOfSteps() == 2


def test_hdf5_range_requests(shared_server: Server, done_job: dict):
    c, url = shared_server.client, f"/v1/jobs/{done_job['id']}/results/results.vtkhdf"
    full = c.get(url)
    size = len(full.content)
    assert full.headers["accept-ranges"] == "bytes"
    r = c.get(url, headers={"Range": "bytes=0-99"})
    assert r.status_code == 206 and r.headers["content-range"] == f"bytes 0-99/{size}"
    assert r.content == full.content[:100]
    r = c.get(url, headers={"Range": "bytes=-64"})
    assert r.status_code == 206 and r.content == full.content[-64:]
    r = c.get(url, headers={"Range": f"bytes={size - 10}-"})
    assert r.status_code == 206 and r.content == full.content[-10:]
    r = c.get(url, headers={"Range": f"bytes={size}-"})
    assert r.status_code == 416 and r.headers["content-type"] == "application/problem+json"
    assert r.headers["content-range"] == f"bytes */{size}"
    r = c.get(url, headers={"Range": "pages=1-2"})
    assert r.status_code == 400 and r.json()["type"] == "/problems/bad-range"
    # resuming a download: If-Range with the ETag
    r = c.get(url, headers={"Range": "bytes=100-", "If-Range": full.headers["etag"]})
    assert r.status_code == 206 and r.content == full.content[100:]


def _read_vtu(data: bytes):
    vtk = pytest.importorskip("vtk")
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.ReadFromInputStringOn()
    reader.SetInputString(data.decode() if isinstance(data, bytes) else data)
    reader.Update()
    return reader.GetOutput()


def test_vtu_frames_and_zip_open_as_a_time_series(shared_server: Server, done_job: dict):
    c, jid = shared_server.client, done_job["id"]
    f0 = c.get(f"/v1/jobs/{jid}/results/frames/0.vtu")
    assert f0.status_code == 200 and b"</VTKFile>" in f0.content
    grid = _read_vtu(f0.content)
    assert grid.GetNumberOfPoints() == 60  # fluid + wall particles of the TINY case
    assert c.get(f"/v1/jobs/{jid}/results/frames/2.vtu").status_code == 404

    z = c.get(f"/v1/jobs/{jid}/results/vtu.zip")
    assert z.status_code == 200 and z.headers["content-type"] == "application/zip"
    with zipfile.ZipFile(io.BytesIO(z.content)) as zf:
        assert set(zf.namelist()) == {"results.pvd", "frames/0.vtu", "frames/1.vtu"}
        pvd = ET.fromstring(zf.read("results.pvd"))
        sets = [(float(d.get("timestep")), d.get("file")) for d in pvd.iter("DataSet")]
        assert sets == [(0.0, "frames/0.vtu"), (pytest.approx(0.002), "frames/1.vtu")]
        for _, name in sets:
            assert zf.read(name) == c.get(f"/v1/jobs/{jid}/results/{name}").content
            assert _read_vtu(zf.read(name)).GetNumberOfPoints() == 60
    # served again from the cache, identical and with a length
    z2 = c.get(f"/v1/jobs/{jid}/results/vtu.zip")
    assert z2.content == z.content and int(z2.headers["content-length"]) == len(z.content)
    pvd = c.get(f"/v1/jobs/{jid}/results/results.pvd")
    assert pvd.status_code == 200 and b"frames/1.vtu" in pvd.content


def test_event_stream_follows_a_job_to_its_end(shared_server: Server):
    job = shared_server.submit({"preset": "poiseuille", "params": {"resolution": 10, "t_end": 0.2}})
    events = []
    with shared_server.client.stream("GET", f"/v1/jobs/{job['id']}/events", timeout=60) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        name = None
        for line in r.iter_lines():
            if line.startswith("event:"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("data:"):
                events.append((name, json.loads(line.split(":", 1)[1])))
    assert events[-1][0] == "end" and events[-1][1]["state"] == "succeeded"
    assert all(n == "progress" for n, _ in events[:-1]) and len(events) >= 2
    progress = [d["progress"] for _, d in events]
    assert progress == sorted(progress) and all(0 <= p <= 1 for p in progress)


def test_idempotency_key_returns_the_same_job(shared_server: Server):
    c = shared_server.client
    body = {"preset": "poiseuille", "params": {"resolution": 10, "t_end": 0.003}}
    r1 = c.post("/v1/jobs", json=body, headers={"Idempotency-Key": "same-key-1"})
    r2 = c.post("/v1/jobs", content=json.dumps(body, indent=3),  # same body, other whitespace
                headers={"Idempotency-Key": "same-key-1", "content-type": "application/json"})
    assert r1.status_code == r2.status_code == 202
    assert r1.json()["id"] == r2.json()["id"] and r2.headers.get("idempotent-replayed") == "true"
    other = c.post("/v1/jobs", json={**body, "params": {"resolution": 12, "t_end": 0.003}},
                   headers={"Idempotency-Key": "same-key-1"})
    assert other.status_code == 422 and other.json()["type"] == "/problems/idempotency-key-reused"
    job = shared_server.wait_state(r1.json()["id"], "succeeded")
    r3 = c.post("/v1/jobs", json=body, headers={"Idempotency-Key": "same-key-1"})  # after it ran, too
    assert r3.json()["id"] == job["id"] and r3.json()["state"] == "succeeded"
    assert job["attempts"] == 1 and runs_of(shared_server, job["id"]) == 1


def test_list_is_newest_first_with_next_links(shared_server: Server):
    c = shared_server.client
    mine = [shared_server.submit(TINY)["id"] for _ in range(5)]
    seen, url, pages = [], "/v1/jobs?limit=2", 0
    while url and pages < 200:
        r = c.get(url)
        assert r.status_code == 200
        page = r.json()
        assert len(page["items"]) <= 2
        seen += [j["id"] for j in page["items"]]
        if page["next"]:
            assert r.headers["link"] == f'<{page["next"]}>; rel="next"'
        url, pages = page["next"], pages + 1
    assert len(seen) == len(set(seen))
    assert [i for i in seen if i in mine] == mine[::-1]
    created = [c.get(f"/v1/jobs/{i}").json()["created_at"] for i in seen]
    assert created == sorted(created, reverse=True)
    only = c.get("/v1/jobs", params={"state": "succeeded", "limit": 100}).json()["items"]
    assert all(j["state"] == "succeeded" for j in only)
    for i in mine:
        shared_server.wait_state(i, "succeeded")


def test_cancel_a_running_job_keeps_its_frames(shared_server: Server, tmp_path: Path):
    c = shared_server.client
    job = shared_server.submit(LONG)
    shared_server.wait_state(job["id"], "running")
    shared_server.wait_frames(job["id"], 3)
    r = c.post(f"/v1/jobs/{job['id']}/cancel", json={})
    assert r.status_code == 202 and r.json()["cancel_requested"] is True
    j = shared_server.wait_state(job["id"], "cancelled", timeout=10)
    assert "cancelled by request" in j["error"] and j["finished_at"]
    assert j["progress"] < 1
    listing = c.get(f"/v1/jobs/{job['id']}/results").json()
    assert listing["frames"] >= 3
    assert c.get(f"/v1/jobs/{job['id']}/results/frames/0.vtu").status_code == 200
    z = c.get(f"/v1/jobs/{job['id']}/results/vtu.zip")
    with zipfile.ZipFile(io.BytesIO(z.content)) as zf:
        assert len([n for n in zf.namelist() if n.startswith("frames/")]) == listing["frames"]
    (tmp_path / "results.vtkhdf").write_bytes(c.get(f"/v1/jobs/{job['id']}/results/results.vtkhdf").content)
    import fpm_core

    assert fpm_core.Result.open(tmp_path).n_frames >= 3
    # cancelling again is harmless; a finished job cannot be cancelled
    assert c.post(f"/v1/jobs/{job['id']}/cancel", json={}).status_code == 200


def test_cancel_and_delete_need_the_right_state(shared_server: Server, done_job: dict):
    c = shared_server.client
    r = c.post(f"/v1/jobs/{done_job['id']}/cancel", json={})
    assert r.status_code == 409 and r.json()["type"] == "/problems/job-state-conflict"
    job = shared_server.submit(LONG)
    shared_server.wait_state(job["id"], "running")
    r = c.delete(f"/v1/jobs/{job['id']}")
    assert r.status_code == 409 and "cancel it first" in r.json()["detail"]
    c.post(f"/v1/jobs/{job['id']}/cancel", json={})
    shared_server.wait_state(job["id"], "cancelled", timeout=10)


def test_delete_removes_the_job_and_its_files(shared_server: Server):
    c = shared_server.client
    job = shared_server.wait_state(shared_server.submit(TINY)["id"], "succeeded")
    jdir = shared_server.data_dir / "jobs" / job["id"]
    assert (jdir / "results.vtkhdf").is_file()
    assert c.get(f"/v1/jobs/{job['id']}/results/vtu.zip").status_code == 200  # creates a cached zip
    r = c.delete(f"/v1/jobs/{job['id']}")
    assert r.status_code == 204
    assert not jdir.exists() and not (shared_server.data_dir / "cache" / job["id"]).exists()
    for path in ("", "/results", "/results/results.vtkhdf", "/events"):
        assert c.get(f"/v1/jobs/{job['id']}{path}").status_code == 404
    assert c.delete(f"/v1/jobs/{job['id']}").status_code == 404


def test_a_job_that_ignores_cancel_is_killed_after_the_grace(shared_server: Server):
    """A kernel that never returns to the progress callback: the supervisor kills its worker
    after FPMFLOW_CANCEL_GRACE_S (3 s here), the job ends cancelled, a new worker starts."""
    c = shared_server.client
    spec = c.get("/v1/presets/poiseuille", params={"resolution": 10, "t_end": 0.002}).json()
    job = shared_server.submit({"case": {**spec, "name": HANG_CASE_NAME}})
    shared_server.wait_state(job["id"], "running")
    before = {w["pid"] for w in c.get("/healthz").json()["workers"]["workers"]}
    assert c.post(f"/v1/jobs/{job['id']}/cancel", json={}).status_code == 202
    j = shared_server.wait_state(job["id"], "cancelled", timeout=20)
    assert "cancel grace" in j["error"]
    health = wait_for(lambda: (h := c.get("/healthz").json())["workers"]["alive"] == 2 and h, 30, what="2 workers")
    assert {w["pid"] for w in health["workers"]["workers"]} != before
    shared_server.wait_state(shared_server.submit(TINY)["id"], "succeeded")


def test_presets(shared_server: Server):
    c = shared_server.client
    names = [p["name"] for p in c.get("/v1/presets").json()["items"]]
    assert {"poiseuille", "couette", "cavity"} <= set(names)
    for name in names:
        spec = c.get(f"/v1/presets/{name}").json()
        assert spec["geometry"]["fluid"] and spec["time"]["t_end"] > 0
    spec = c.get("/v1/presets/cavity", params={"resolution": 4, "t_end": 0.001}).json()
    assert spec["geometry"]["fluid"][0]["counts"] == [4, 4]
    job = shared_server.submit({"case": spec})  # a preset's spec, submitted as a case
    assert shared_server.wait_state(job["id"], "succeeded")["source"] == {"case": spec["name"]}
    assert c.get("/v1/presets/cavity", params={"resolution": -1}).status_code == 422


def test_openapi_and_docs(shared_server: Server):
    c = shared_server.client
    doc = c.get("/openapi.json").json()
    for path in ("/v1/jobs", "/v1/jobs/{job_id}", "/v1/jobs/{job_id}/events", "/v1/jobs/{job_id}/cancel",
                 "/v1/jobs/{job_id}/results", "/v1/jobs/{job_id}/results/results.vtkhdf",
                 "/v1/jobs/{job_id}/results/frames/{name}", "/v1/jobs/{job_id}/results/vtu.zip",
                 "/v1/presets", "/v1/presets/{name}", "/healthz"):
        assert path in doc["paths"], path
    assert {"JobCreate", "CaseSpec", "JobView", "Problem"} <= set(doc["components"]["schemas"])
    body = doc["paths"]["/v1/jobs"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert body == {"$ref": "#/components/schemas/JobCreate"}
    r = c.get("/docs")
    assert r.status_code == 200 and "swagger" in r.text.lower()


def test_healthz(shared_server: Server):
    h = shared_server.client.get("/healthz").json()
    assert h["status"] == "ok" and h["workers"]["configured"] == 2
    assert set(h["jobs"]) == {"queued", "running", "succeeded", "failed", "cancelled"}
