"""The API does what its OpenAPI document says (issue 10, defect 5): empty ``after=`` and the
body's one-of rule, ``Allow`` on 405, the documented error statuses, case artifacts of study
jobs and of jobs that have not written a frame yet, and a DELETE during a ``vtu.zip`` build.

The service has no workers: jobs stay queued until a test cancels them (a queued job is
cancelled at once), and a test plants the frame files it needs.
"""

from __future__ import annotations

import os
import threading
import time

import jsonschema_rs
import pytest

from .conftest import TINY, Server, wait_for


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("drift") / "data", workers=0).start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def doc(srv) -> dict:
    return srv.client.get("/openapi.json").json()


def body_is_valid(doc: dict, body: object) -> bool:
    schema = {"$ref": "#/components/schemas/JobCreate", "components": doc["components"]}
    return jsonschema_rs.validator_for(schema).is_valid(body)


def ended_job(srv: Server) -> str:
    job_id = srv.submit(TINY)["id"]
    assert srv.client.post(f"/v1/jobs/{job_id}/cancel", json={}).status_code == 200  # queued: cancelled at once
    return job_id


def test_empty_after_is_the_first_page(srv):
    ended_job(srv)
    r = srv.client.get("/v1/jobs?after=&limit=5")
    assert r.status_code == 200, r.text
    assert r.json()["items"] == srv.client.get("/v1/jobs?limit=5").json()["items"]


def test_after_is_documented_as_an_id(doc):
    (after,) = [p for p in doc["paths"]["/v1/jobs"]["get"]["parameters"] if p["name"] == "after"]
    pattern = after["schema"]["anyOf"][0]["pattern"] if "anyOf" in after["schema"] else after["schema"]["pattern"]
    assert pattern == "^([0-9a-f]{32})?$"


@pytest.mark.parametrize("body, valid", [
    ({}, False),
    ({"preset": "poiseuille"}, True),
    ({"preset": "poiseuille", "params": {"re": 1}}, True),
    ({"preset": "poiseuille", "case": None, "study": None}, True),
    ({"preset": "poiseuille", "study": {}}, False),
    ({"study": {}}, True),
    ({"study": {}, "params": {"re": 1}}, False),
    ({"preset": None}, False),
])
def test_the_schema_says_exactly_one_of_case_preset_study(srv, doc, body, valid):
    """The schema allowed ``{}`` (every field optional) and the service answered 422."""
    assert body_is_valid(doc, body) is valid
    if not valid:
        r = srv.client.post("/v1/jobs", json=body)
        assert r.status_code == 422, r.text


def test_405_allows_every_method_of_the_path(srv):
    job_id = ended_job(srv)
    for path, allowed in ((f"/v1/jobs/{job_id}", "DELETE, GET"), ("/v1/jobs", "GET, POST"),
                          (f"/v1/jobs/{job_id}/cancel", "POST")):
        r = srv.client.request("PUT", path)
        assert r.status_code == 405 and r.headers["allow"] == allowed, (path, r.headers)
        assert r.headers["content-type"] == "application/problem+json"


@pytest.mark.parametrize("path, method, codes", [
    ("/v1/jobs", "post", {"202", "400", "413", "415", "422", "503"}),
    ("/v1/jobs/{job_id}/results/results.vtkhdf", "get", {"200", "206", "400", "404", "409", "416"}),
    ("/v1/jobs/{job_id}/results/vtu.zip", "get", {"200", "206", "400", "404", "409", "416"}),
    ("/v1/jobs/{job_id}/results/frames/{name}", "get", {"200", "206", "400", "404", "416"}),
    ("/v1/jobs/{job_id}/results/results.csv", "get", {"200", "206", "400", "404", "409", "416"}),
    ("/v1/jobs/{job_id}/results/results.pvd", "get", {"200", "404", "409"}),
    ("/healthz", "get", {"200", "503"}),
])
def test_error_statuses_are_documented(doc, path, method, codes):
    assert codes <= set(doc["paths"][path][method]["responses"]), doc["paths"][path][method]["responses"].keys()


def test_bad_ranges_answer_as_documented(srv):
    job_id = ended_job(srv)
    frames = srv.data_dir / "jobs" / job_id / "frames"
    frames.mkdir(parents=True)
    (frames / "0.vtu").write_bytes(b"<VTKFile>" + b" " * 100 + b"</VTKFile>")
    url = f"/v1/jobs/{job_id}/results/frames/0.vtu"
    assert srv.client.get(url, headers={"Range": "lines=1-2"}).status_code == 400
    r = srv.client.get(url, headers={"Range": "bytes=5000-"})
    assert r.status_code == 416 and r.headers["content-range"] == "bytes */119"
    assert srv.client.get(url, headers={"Range": "bytes=0-8"}).content == b"<VTKFile>"


def test_a_study_job_has_no_case_artifacts(srv):
    """Study jobs were linked to (and answered 409 for) results.vtkhdf, results.pvd and vtu.zip."""
    study = srv.submit({"study": {"cases": ["poiseuille"], "methods": ["fpm"], "channel_resolutions": [10]}})
    for name in ("results.vtkhdf", "results.pvd", "vtu.zip"):
        r = srv.client.get(f"/v1/jobs/{study['id']}/results/{name}")
        assert r.status_code == 404 and "is a study" in r.json()["detail"], (name, r.text)
    assert srv.client.get(f"/v1/jobs/{study['id']}/results/summary.md").status_code == 409  # not ended yet


def test_frames_of_a_job_not_started_yet_are_not_ready(srv):
    job_id = srv.submit(TINY)["id"]  # queued for ever: no workers
    for name in ("results.pvd", "vtu.zip", "results.vtkhdf"):
        r = srv.client.get(f"/v1/jobs/{job_id}/results/{name}")
        assert r.status_code == 409 and r.json()["type"] == "/problems/results-not-ready", (name, r.text)
    srv.client.post(f"/v1/jobs/{job_id}/cancel", json={})
    assert srv.client.get(f"/v1/jobs/{job_id}/results/vtu.zip").status_code == 404  # ended with none


def test_delete_during_a_vtu_zip_build(srv):
    """The download gave a 500 when a DELETE moved the frames away mid-build; now 404, and
    no cache directory is left behind."""
    job_id = ended_job(srv)
    frames = srv.data_dir / "jobs" / job_id / "frames"
    frames.mkdir(parents=True)
    (frames / "0.vtu").write_bytes(os.urandom(8 << 20) + b"</VTKFile>")  # incompressible: a slow zip
    for k in range(1, 40):  # 320 MB to compress, 8 MB on disk
        os.link(frames / "0.vtu", frames / f"{k}.vtu")
    cache = srv.data_dir / "cache" / job_id
    result: dict = {}

    def download():
        with srv.client.stream("GET", f"/v1/jobs/{job_id}/results/vtu.zip") as r:
            result["status"], result["body"] = r.status_code, r.read()

    t = threading.Thread(target=download)
    t.start()
    wait_for(lambda: cache.is_dir() and any(p.name.endswith(".zip.part") for p in cache.iterdir()), 30, 0.005,
             "the zip build to start")
    assert srv.client.delete(f"/v1/jobs/{job_id}").status_code == 204
    t.join(60)
    assert result["status"] == 404, (result["status"], result["body"][:300])
    time.sleep(0.2)
    assert not cache.exists() and not (srv.data_dir / "jobs" / job_id).exists()
    assert srv.client.get("/healthz").status_code == 200
