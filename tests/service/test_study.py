"""Study jobs ({"study": StudySpec}): the speed-vs-error sweep run by a worker, its report files
served, bad bodies and limits rejected before a job exists, cancel, restart, client and CLI."""

from __future__ import annotations

import csv
import io
import json
import math
import sqlite3
from pathlib import Path

import pytest

from service.store import SCHEMA_VERSION, Store

from .conftest import TINY, Server, wait_for
from .test_result_paths import assert_404, raw_get

fc = pytest.importorskip("fpmflow_client")
from fpmflow_client import cli  # noqa: E402

SMALL = {"study": {"cases": ["poiseuille"], "methods": ["fpm", "sph"], "channel_resolutions": [10, 12]}}
"""4 runs of 5000 steps on 24-40 particles: a few seconds."""

ONE_RUN = {"study": {"cases": ["poiseuille"], "methods": ["fpm"], "channel_resolutions": [10]}}

STUDY_NAMES = {"summary.md", "results.csv", "pareto.png"}
PNG = b"\x89PNG\r\n\x1a\n"


def job_count(server: Server) -> int:
    return sum(server.client.get("/healthz").json()["jobs"].values())


def csv_rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


@pytest.fixture(scope="module")
def study(shared_server: Server) -> dict:
    """Submit SMALL, follow its event stream to the end; the job's events and its final view."""
    r = shared_server.client.post("/v1/jobs", json=SMALL)
    assert r.status_code == 202, r.text
    first = r.json()
    events = []
    with shared_server.client.stream("GET", f"/v1/jobs/{first['id']}/events", timeout=180) as s:
        event = None
        for line in s.iter_lines():
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("data: "):
                events.append((event, json.loads(line[6:])))
    return {"response": r, "first": first, "events": events, "job": shared_server.job(first["id"])}


def test_study_submit_view_and_progress(study):
    r, first = study["response"], study["first"]
    assert r.headers["location"] == f"/v1/jobs/{first['id']}"
    assert first["kind"] == "study" and first["state"] in ("queued", "running")
    assert first["n_steps"] == 4 and first["particles"] == 84 and first["t_end"] == 0.5 and first["frames"] == 0
    assert first["source"] == {"study": {"cases": ["poiseuille"], "methods": ["fpm", "sph"],
                                         "channel_resolutions": [10, 12], "cavity_resolutions": [10, 20, 40],
                                         "vortex_resolutions": [20, 40]}}
    assert first["name"] == "study_poiseuille"
    kinds = [e for e, _ in study["events"]]
    assert kinds[-1] == "end" and study["events"][-1][1]["state"] == "succeeded"
    running = [j for e, j in study["events"] if j["state"] == "running"]
    assert running, "no progress event while the study ran"
    for j in running:
        assert j["n_steps"] == 4 and 0 <= j["step"] <= 4 and j["progress"] == pytest.approx(j["step"] / 4)
        assert j["t_end"] == 0.5 and 0 <= j["t"] <= 0.5
        assert j["eta_s"] is None or j["eta_s"] >= 0
    assert [j["step"] for j in running] == sorted(j["step"] for j in running)
    job = study["job"]
    assert job["state"] == "succeeded" and job["progress"] == 1.0 and job["step"] == 4 and job["error"] is None
    assert job["eta_s"] is None and job["attempts"] == 1


def test_study_results_listed_and_served(study, shared_server: Server):
    job_id = study["job"]["id"]
    listing = shared_server.client.get(f"/v1/jobs/{job_id}/results").json()
    assert listing["state"] == "succeeded" and listing["frames"] == 0
    items = {a["name"]: a for a in listing["artifacts"]}
    assert set(items) == STUDY_NAMES
    assert items["pareto.png"]["media_type"] == "image/png"
    assert items["results.csv"]["media_type"].startswith("text/csv")
    assert items["summary.md"]["media_type"].startswith("text/markdown")
    files = {}
    for name, a in items.items():
        assert a["ready"] is True and a["href"] == f"/v1/jobs/{job_id}/results/{name}"
        r = shared_server.client.get(a["href"])
        assert r.status_code == 200, r.text
        assert r.headers["content-type"].split(";")[0] == a["media_type"].split(";")[0]
        assert len(r.content) == a["size"] > 0
        files[name] = r.content
    assert files["pareto.png"].startswith(PNG)

    rows = csv_rows(files["results.csv"].decode())
    assert sorted((r["method"], int(r["resolution"])) for r in rows) == [("fpm", 10), ("fpm", 12), ("sph", 10), ("sph", 12)]
    assert {r["case"] for r in rows} == {"poiseuille"}
    for r in rows:
        if r["method"] == "fpm":
            assert math.isfinite(float(r["max_error_pct"])) and 0 < float(r["max_error_pct"]) < 100, r
            assert math.isfinite(float(r["rms_error_pct"])) and int(r["steps"]) == 5000
    summary = files["summary.md"].decode()
    assert summary.startswith("# Speed against error")
    for method in ("fpm", "sph"):
        for n in (10, 12):
            assert f"| poiseuille | {method} | {n} |" in summary
    assert "![Pareto plot](pareto.png)" in summary

    r = shared_server.client.get(f"/v1/jobs/{job_id}/results/results.csv", headers={"Range": "bytes=0-3"})
    assert r.status_code == 206 and r.content == b"case"
    spec = shared_server.client.get(f"/v1/jobs/{job_id}/spec").json()
    assert spec == study["first"]["source"]["study"]


def test_study_result_paths_are_only_the_report(study, shared_server: Server):
    job_id = study["job"]["id"]
    base = f"/v1/jobs/{job_id}/results"
    (shared_server.data_dir / "jobs" / job_id / "notes.txt").write_text("not served")
    for target in ("notes.txt", "runs", "runs%2Fpoiseuille_fpm_10%2Fresults.vtkhdf", "runs/poiseuille_fpm_10/results.vtkhdf",
                   "..%2F..%2Fjobs.sqlite", "%2e%2e%2fjobs.sqlite", "SUMMARY.md", "summary.md%00",
                   "%2Fsummary.md", "summary.md%2F..%2Fresults.csv", ".results.csv.part", "results.vtkhdf",
                   "results.pvd", "vtu.zip", "frames/0.vtu"):
        assert_404(shared_server, f"{base}/{target}")
    assert raw_get(shared_server, f"{base}/summary.md")[0] == 200
    case_job = shared_server.wait_state(shared_server.submit(TINY)["id"], "succeeded")["id"]
    for name in STUDY_NAMES:
        assert_404(shared_server, f"/v1/jobs/{case_job}/results/{name}")
    assert not {a["name"] for a in shared_server.client.get(f"/v1/jobs/{case_job}/results").json()["artifacts"]
                } & STUDY_NAMES


BAD = [
    ({"study": {"cases": ["dam_break"]}}, "study.cases.0"),
    ({"study": {"cases": []}}, "study.cases"),
    ({"study": {"cases": ["poiseuille", "poiseuille"]}}, "study.cases"),
    ({"study": {"methods": ["fpm", "weno"]}}, "study.methods.1"),
    ({"study": {"channel_resolutions": [10, 5]}}, "study.channel_resolutions.1"),
    ({"study": {"channel_resolutions": [2]}}, "study.channel_resolutions.0"),
    ({"study": {"cavity_resolutions": [10, 161]}}, "study.cavity_resolutions.1"),
    ({"study": {"cavity_resolutions": [10.0]}}, "study.cavity_resolutions.0"),
    ({"study": {"cavity_resolutions": [True]}}, "study.cavity_resolutions.0"),
    ({"study": {"channel_resolutions": ["10"]}}, "study.channel_resolutions.0"),
    ({"study": {"channel_resolutions": list(range(10, 180, 10))}}, "study.channel_resolutions"),
    ({"study": {"t_end": 0.1}}, "study.t_end"),
    ({"study": "poiseuille"}, "study"),
    ({"study": None}, "(body)"),
    ({"study": {}, "preset": "poiseuille"}, "(body)"),
    ({"study": {}, "params": {"re": 0.1}}, "(body)"),
]


@pytest.mark.parametrize("body,path", BAD, ids=[p + f"[{i}]" for i, (_, p) in enumerate(BAD)])
def test_study_bad_bodies_are_422_with_paths(shared_server: Server, body, path):
    before = job_count(shared_server)
    r = shared_server.client.post("/v1/jobs", json=body)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    problem = r.json()
    assert problem["type"] == "/problems/validation-error"
    assert path in [e["path"] for e in problem["errors"]], problem
    assert job_count(shared_server) == before


def test_study_over_the_default_limits_is_422_limit_exceeded(shared_server: Server):
    before = job_count(shared_server)
    every = list(range(10, 170, 10))  # 3 cases x 4 methods x 16 resolutions: 192 runs, 7e10 particle-steps
    r = shared_server.client.post("/v1/jobs", json={"study": {"channel_resolutions": every,
                                                              "cavity_resolutions": every}})
    assert r.status_code == 422, r.text
    p = r.json()
    assert p["type"] == "/problems/limit-exceeded"
    assert p["size"]["runs"] == 192 and p["size"]["particle_steps"] > p["limits"]["particle_steps"]
    assert p["limits"]["runs"] == 100 and {e["path"] for e in p["errors"]} == {"study"}
    assert "FPMFLOW_MAX_STUDY_RUNS" in p["detail"] and "FPMFLOW_MAX_STUDY_PARTICLE_STEPS" in p["detail"]
    assert job_count(shared_server) == before


def test_study_limits_idempotency_and_restart(make_server):
    limits = {"FPMFLOW_MAX_STUDY_RUNS": "3", "FPMFLOW_MAX_PARTICLES": "1000", "FPMFLOW_MAX_STEPS": "100000"}
    srv = make_server(workers=0, env=limits, name="study")
    c = srv.client
    r = c.post("/v1/jobs", json=SMALL)  # 4 runs > 3
    assert r.status_code == 422 and r.json()["type"] == "/problems/limit-exceeded", r.text
    assert r.json()["errors"][0]["path"] == "study" and "FPMFLOW_MAX_STUDY_RUNS" in r.json()["detail"]
    # the run at 80 particles across has 3280 particles > 1000: the path names that resolution
    r = c.post("/v1/jobs", json={"study": {"cases": ["couette"], "methods": ["fpm"],
                                           "channel_resolutions": [10, 80]}})
    assert r.status_code == 422, r.text
    p = r.json()
    assert p["type"] == "/problems/limit-exceeded" and p["size"]["particles"] == 3280
    assert [e["path"] for e in p["errors"]] == ["study.channel_resolutions.1"]
    assert "FPMFLOW_MAX_PARTICLES" in p["errors"][0]["message"] and p["limits"]["particles"] == 1000
    assert job_count(srv) == 0

    a = c.post("/v1/jobs", json=ONE_RUN, headers={"Idempotency-Key": "study-1"})
    b = c.post("/v1/jobs", json=ONE_RUN, headers={"Idempotency-Key": "study-1"})
    assert a.status_code == b.status_code == 202 and a.json()["id"] == b.json()["id"]
    assert b.headers["idempotent-replayed"] == "true"
    other = {"study": {**ONE_RUN["study"], "channel_resolutions": [12]}}
    r = c.post("/v1/jobs", json=other, headers={"Idempotency-Key": "study-1"})
    assert r.status_code == 422 and r.json()["type"] == "/problems/idempotency-key-reused"
    job_id = a.json()["id"]
    assert srv.job(job_id)["state"] == "queued" and job_count(srv) == 1
    srv.stop()

    srv = make_server(workers=1, env=limits, name="study")  # the same data dir: the queued study runs
    job = srv.wait_state(job_id, {"succeeded", "failed", "cancelled"}, timeout=120)
    assert job["state"] == "succeeded" and job["kind"] == "study" and job["step"] == job["n_steps"] == 1, job
    names = {a["name"] for a in srv.client.get(f"/v1/jobs/{job_id}/results").json()["artifacts"]}
    assert names == STUDY_NAMES
    assert len(csv_rows(srv.client.get(f"/v1/jobs/{job_id}/results/results.csv").text)) == 1
    with sqlite3.connect(srv.data_dir / "jobs.sqlite") as db:
        assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert db.execute("SELECT kind FROM jobs WHERE id = ?", (job_id,)).fetchone()[0] == "study"


def test_study_cancel_stops_it_and_keeps_the_finished_runs(shared_server: Server):
    # run 1 is a second; run 2 (80 across: 3280 particles, 20 000 steps) would take a minute or more
    body = {"study": {"cases": ["poiseuille"], "methods": ["fpm"], "channel_resolutions": [10, 80]}}
    job_id = shared_server.submit(body)["id"]
    shared_server.wait_state(job_id, "running", timeout=60)
    wait_for(lambda: shared_server.job(job_id)["step"] >= 1, 120, 0.05, "the first run to finish")
    j = shared_server.job(job_id)
    assert j["state"] == "running" and j["step"] == 1 and j["progress"] == 0.5, j
    r = shared_server.client.get(f"/v1/jobs/{job_id}/results/results.csv")
    assert r.status_code == 409 and r.json()["type"] == "/problems/results-not-ready"
    r = shared_server.client.post(f"/v1/jobs/{job_id}/cancel", json={})
    assert r.status_code == 202, r.text
    job = shared_server.wait_state(job_id, {"cancelled", "succeeded", "failed"}, timeout=10)
    assert job["state"] == "cancelled", job
    assert job["error"].startswith("cancelled by request after 1 of 2 runs, in run 2 (poiseuille fpm 80)"), job
    assert "results.csv holds the 1 finished run" in job["error"]
    listing = shared_server.client.get(f"/v1/jobs/{job_id}/results").json()
    assert [a["name"] for a in listing["artifacts"]] == ["results.csv"] and listing["artifacts"][0]["ready"]
    rows = csv_rows(shared_server.client.get(f"/v1/jobs/{job_id}/results/results.csv").text)
    assert [(r["method"], r["resolution"]) for r in rows] == [("fpm", "10")]
    r = shared_server.client.get(f"/v1/jobs/{job_id}/results/summary.md")
    assert r.status_code == 404 and "did not finish" in r.json()["detail"]
    runs = shared_server.data_dir / "jobs" / job_id / "runs"
    assert (runs / "poiseuille_fpm_10" / "results.vtkhdf").is_file()
    assert (runs / "poiseuille_fpm_80" / "results.vtkhdf").is_file()  # the stopped run's frames stay


def test_study_client_and_cli(shared_server: Server, tmp_path: Path, capsys):
    with fc.Client(shared_server.url) as c:
        job = c.submit_study(cases=["poiseuille"], methods=["fpm"], channel_resolutions=[10])
        assert job.kind == "study" and job.source["study"]["channel_resolutions"] == [10]
        done = c.wait(job.id, timeout=120, check=True)
        assert done.succeeded and done.step == done.n_steps == 1
        out = c.download(job.id, tmp_path / "py")
        assert {p.name for p in out.iterdir()} == STUDY_NAMES
        assert (out / "pareto.png").read_bytes().startswith(PNG)
        again = c.submit({"study": {"cases": ["poiseuille"], "methods": ["fpm"], "channel_resolutions": [10]}})
        assert again.kind == "study" and again.source == job.source
        with pytest.raises(fc.ValidationFailed) as exc:
            c.submit_study({"cases": ["cavity"], "cavity_resolutions": [3]})
        assert [e.path for e in exc.value.errors] == ["study.cavity_resolutions.0"]
        assert c.wait(again.id, timeout=120).succeeded

    capsys.readouterr()
    code = cli.main(["--url", shared_server.url, "study", "--case", "cavity", "--method", "fpm", "--resolution", "5",
                     "--wait", "-q", "--download", str(tmp_path / "cli")])
    out, err = capsys.readouterr()
    assert code == 0, err
    job_id = out.strip().splitlines()[0]
    assert "succeeded" in err and {p.name for p in (tmp_path / "cli").iterdir()} == STUDY_NAMES
    with fc.Client(shared_server.url) as c:
        src = c.get(job_id).source["study"]
    assert src["cases"] == ["cavity"] and src["cavity_resolutions"] == [5] and src["channel_resolutions"] == [10, 20, 40, 80]
    rows = csv_rows((tmp_path / "cli" / "results.csv").read_text())
    assert [(r["case"], r["method"], r["resolution"]) for r in rows] == [("cavity", "fpm", "5")]

    code = cli.main(["--url", shared_server.url, "study", "--case", "poiseuille", "--resolution", "7"])
    _, err = capsys.readouterr()
    assert code == 2 and "study.channel_resolutions.0" in err


V1_SCHEMA = """
CREATE TABLE jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE,
    state TEXT NOT NULL CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    name TEXT NOT NULL, source_json TEXT NOT NULL, spec_json TEXT NOT NULL, idempotency_key TEXT UNIQUE,
    request_hash TEXT, particles INTEGER, n_steps INTEGER, planned_frames INTEGER, step INTEGER NOT NULL DEFAULT 0,
    t REAL NOT NULL DEFAULT 0, t_end REAL, eta_s REAL, wall_s REAL, frames INTEGER NOT NULL DEFAULT 0,
    created_at REAL NOT NULL, started_at REAL, finished_at REAL, updated_at REAL NOT NULL,
    cancel_requested_at REAL, error TEXT, worker_id TEXT, worker_pid INTEGER, attempts INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX jobs_by_state ON jobs (state, seq);
CREATE INDEX jobs_by_worker ON jobs (worker_id) WHERE state = 'running';
INSERT INTO jobs (id, state, name, source_json, spec_json, created_at, updated_at)
    VALUES ('a' || hex(randomblob(15)) || 'b', 'succeeded', 'old', '{"case": "old"}', '{}', 1, 1);
PRAGMA user_version = 1;
"""


def test_study_store_migrates_a_version_1_database(tmp_path: Path):
    path = tmp_path / "jobs.sqlite"
    with sqlite3.connect(path) as db:
        db.executescript(V1_SCHEMA)
    store = Store(path)
    store.init()
    store.init()  # idempotent
    old, = store.list(10)[0]
    assert old.kind == "case" and old.name == "old" and old.source == {"case": "old"}
    assert old.history == []  # version 3: rows from before start with an empty history
    job, created = store.create(job_id="c" * 32, name="study_x", source={"study": {}}, spec_json="{}",
                                particles=1, n_steps=2, planned_frames=None, t_end=0.5, kind="study")
    assert created and job.kind == "study" and store.get("c" * 32).kind == "study"
    assert [h["state"] for h in store.get("c" * 32).history] == ["queued"]
    with pytest.raises(sqlite3.IntegrityError):
        store.create(job_id="d" * 32, name="x", source={}, spec_json="{}", particles=1, n_steps=1,
                     planned_frames=None, t_end=None, kind="sweep")
    assert old.owner == "anonymous"  # version 3: jobs of earlier versions belong to the open service's owner
    for owner in ("alice", "bob"):  # and an idempotency key is unique per owner only
        _, created = store.create(job_id=owner.ljust(32, "0"), name="x", source={}, spec_json="{}", particles=1,
                                  n_steps=1, planned_frames=None, t_end=None, idempotency_key="k", owner=owner)
        assert created
    store.close()
    with sqlite3.connect(path) as db:
        assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
