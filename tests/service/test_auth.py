"""Owners and tokens, per-owner budgets and browser safety, against a real service.

A job belongs to the owner whose token submitted it: another owner gets 404 for it on every
route, an admin sees all; idempotency keys are per owner; no token, or a wrong one, is a 401
with ``WWW-Authenticate``; tokens never reach the log.
"""

from __future__ import annotations

import subprocess
import sys
import uuid

import httpx
import pytest

from service.store import Store

from .conftest import LONG, REPO, TINY, Server, wait_for

ALICE, BOB, ROOT = "alice-token-0123456789", "bob-token-0123456789ab", "root-token-0123456789ab"


@pytest.fixture(scope="module")
def tokens_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("tokens") / "tokens"
    path.write_text(f"# owner token [admin]\nalice {ALICE}\nbob   {BOB}   # a comment\n\nroot {ROOT} admin\n")
    return path


@pytest.fixture(scope="module")
def srv(tmp_path_factory, tokens_file, warm_numba):
    s = Server(tmp_path_factory.mktemp("auth") / "data", workers=0,
               env={"FPMFLOW_TOKENS_FILE": str(tokens_file), "FPMFLOW_MAX_QUEUED_PER_OWNER": "3"})
    s.start()
    yield s
    s.stop()


def as_(token: str | None) -> dict[str, str]:
    return {} if token is None else {"Authorization": f"Bearer {token}"}


def test_no_token_or_a_bad_one_is_401(srv):
    for headers, error in ((as_(None), None), (as_("not-a-token-of-this-service"), "invalid_token"),
                           ({"Authorization": "Basic YWxpY2U6eA=="}, "invalid_token")):
        r = srv.client.get("/v1/jobs", headers=headers)
        assert r.status_code == 401 and r.headers["content-type"].startswith("application/problem+json"), r.text
        challenge = r.headers["www-authenticate"]
        assert challenge.startswith("Bearer realm=") and ((error in challenge) if error else "error" not in challenge)
    assert srv.client.get("/healthz").status_code == 200  # health checks need no token


def test_another_owners_job_does_not_exist_for_it(srv):
    job = srv.client.post("/v1/jobs", json=TINY, headers=as_(ALICE)).json()
    assert job["owner"] == "alice"
    jid = job["id"]
    for method, path in (("GET", f"/v1/jobs/{jid}"), ("GET", f"/v1/jobs/{jid}/spec"),
                         ("GET", f"/v1/jobs/{jid}/events"), ("GET", f"/v1/jobs/{jid}/results"),
                         ("GET", f"/v1/jobs/{jid}/results/vtu.zip"), ("POST", f"/v1/jobs/{jid}/cancel"),
                         ("DELETE", f"/v1/jobs/{jid}")):
        r = srv.client.request(method, path, headers=as_(BOB), json={} if method == "POST" else None)
        assert r.status_code == 404, (method, path, r.status_code, r.text)
    assert jid not in {j["id"] for j in srv.client.get("/v1/jobs", headers=as_(BOB)).json()["items"]}
    assert jid in {j["id"] for j in srv.client.get("/v1/jobs", headers=as_(ALICE)).json()["items"]}
    assert jid in {j["id"] for j in srv.client.get("/v1/jobs", headers=as_(ROOT)).json()["items"]}
    assert srv.client.get(f"/v1/jobs/{jid}", headers=as_(ROOT)).status_code == 200
    assert srv.client.post(f"/v1/jobs/{jid}/cancel", json={}, headers=as_(ALICE)).json()["state"] == "cancelled"


def test_idempotency_keys_are_per_owner(srv):
    key = {"Idempotency-Key": "same-key"}
    a = srv.client.post("/v1/jobs", json=TINY, headers={**as_(ALICE), **key})
    b = srv.client.post("/v1/jobs", json={**TINY, "params": {**TINY["params"], "t_end": 0.001}},
                        headers={**as_(BOB), **key})
    assert a.status_code == b.status_code == 202 and a.json()["id"] != b.json()["id"]
    again = srv.client.post("/v1/jobs", json=TINY, headers={**as_(ALICE), **key})
    assert again.json()["id"] == a.json()["id"] and again.headers["idempotent-replayed"] == "true"
    reused = srv.client.post("/v1/jobs", json={"preset": "couette"}, headers={**as_(BOB), **key})
    assert reused.status_code == 422 and a.json()["id"] not in reused.text  # names only bob's own job
    for job in (a.json(), b.json()):
        srv.client.post(f"/v1/jobs/{job['id']}/cancel", json={}, headers=as_(ROOT))


def test_one_owner_cannot_fill_the_queue(srv):
    owned = []
    for _ in range(3):
        r = srv.client.post("/v1/jobs", json=TINY, headers=as_(ALICE))
        assert r.status_code == 202, r.text
        owned.append(r.json()["id"])
    r = srv.client.post("/v1/jobs", json=TINY, headers=as_(ALICE))
    assert r.status_code == 429 and "FPMFLOW_MAX_QUEUED_PER_OWNER" in r.json()["detail"], r.text
    other = srv.client.post("/v1/jobs", json=TINY, headers=as_(BOB))
    assert other.status_code == 202, other.text
    for jid in [*owned, other.json()["id"]]:
        srv.client.post(f"/v1/jobs/{jid}/cancel", json={}, headers=as_(ROOT))


def test_tokens_never_reach_the_log(srv):
    srv.client.get("/v1/jobs", headers=as_("a-wrong-token-that-must-not-be-logged"))
    log = srv.log()
    for token in (ALICE, BOB, ROOT, "a-wrong-token-that-must-not-be-logged"):
        assert token not in log


def test_a_form_post_cannot_change_anything(srv):
    """A cross-site HTML form can send only simple content types and no Authorization header."""
    job = srv.client.post("/v1/jobs", json=TINY, headers=as_(ALICE)).json()
    for content_type in ("application/x-www-form-urlencoded", "multipart/form-data; boundary=x", "text/plain"):
        r = httpx.post(f"{srv.url}/v1/jobs/{job['id']}/cancel", content=b"a=1",
                       headers={"content-type": content_type})
        assert r.status_code in (401, 415), r.text  # no token: refused before anything else
    assert srv.client.get(f"/v1/jobs/{job['id']}", headers=as_(ALICE)).json()["state"] == "queued"
    srv.client.post(f"/v1/jobs/{job['id']}/cancel", json={}, headers=as_(ALICE))


def test_a_bad_tokens_file_stops_the_start_with_one_line(tmp_path):
    bad = tmp_path / "tokens"
    bad.write_text("alice short\n")
    r = subprocess.run([sys.executable, "-m", "service", "--data-dir", str(tmp_path / "d"), "--workers", "0",
                        "--port", "0", "--tokens", str(bad)], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "line 1" in r.stderr and "shorter than 16" in r.stderr, r.stderr
    assert "short" not in r.stderr.replace("shorter", "")  # the token itself is not echoed
    assert "Traceback" not in r.stderr


def test_no_tokens_file_means_loopback_only(tmp_path):
    r = subprocess.run([sys.executable, "-m", "service", "--host", "0.0.0.0", "--data-dir", str(tmp_path / "d"),
                        "--workers", "0", "--port", "0"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--insecure-no-auth" in r.stderr and "tokens" in r.stderr, r.stderr


def test_open_service_checks_host_and_posts(make_server):
    """Without tokens (loopback): DNS rebinding (a foreign Host) and form posts are refused."""
    s = make_server(workers=0)
    r = s.client.get("/v1/jobs", headers={"Host": "attacker.example"})
    assert r.status_code == 400 and r.json()["type"] == "/problems/host-not-allowed", r.text
    assert s.client.get("/v1/jobs", headers={"Host": f"localhost:{s.port}"}).status_code == 200
    job = s.submit(TINY)
    r = s.client.post(f"/v1/jobs/{job['id']}/cancel", content=b"x=1",
                      headers={"content-type": "application/x-www-form-urlencoded"})
    assert r.status_code == 415 and "form posts are refused" in r.json()["detail"], r.text
    r = s.client.post(f"/v1/jobs/{job['id']}/cancel")  # no body, no content type: a no-cors fetch
    assert r.status_code == 415, r.text
    assert s.job(job["id"])["state"] == "queued"
    assert s.client.post(f"/v1/jobs/{job['id']}/cancel", json={}).json()["state"] == "cancelled"


def test_event_streams_are_capped_per_owner(make_server):
    s = make_server(workers=0, env={"FPMFLOW_MAX_STREAMS_PER_OWNER": "2"})
    job = s.submit(TINY)  # stays queued: no workers
    url = f"{s.url}/v1/jobs/{job['id']}/events"
    with httpx.Client(timeout=10) as c1, httpx.Client(timeout=10) as c2:
        with c1.stream("GET", url) as first, c2.stream("GET", url) as second:
            assert first.status_code == second.status_code == 200
            lines = first.iter_lines(), second.iter_lines()  # kept: a dropped iterator closes its stream
            assert [next(it) for it in lines] == ["retry: 2000"] * 2
            third = s.client.get(f"/v1/jobs/{job['id']}/events")
            assert third.status_code == 429 and third.headers["retry-after"], third.text
    # closed streams are uncounted
    with httpx.Client(timeout=10) as c3:
        def opens():
            with c3.stream("GET", url) as again:
                return again.status_code == 200
        wait_for(opens, 10, 0.1, "a stream slot to free up")


def test_a_job_over_the_wall_clock_limit_fails(make_server):
    s = make_server(workers=1, env={"FPMFLOW_MAX_JOB_WALL_S": "2"})
    job = s.submit(LONG)
    done = s.wait_state(job["id"], {"succeeded", "failed", "cancelled"}, timeout=120)
    assert done["state"] == "failed" and done["error"].startswith("budget exceeded"), done
    assert "FPMFLOW_MAX_JOB_WALL_S" in done["error"] and done["frames"] >= 1


def test_free_workers_go_to_the_owner_with_fewest_running(tmp_path):
    store = Store(tmp_path / "jobs.sqlite")
    store.init()

    def queue(owner: str) -> str:
        job, _ = store.create(job_id=uuid.uuid4().hex, name="x", source={},
                              spec_json="{}", particles=1, n_steps=1, planned_frames=1, t_end=1.0, owner=owner)
        return job.id

    alice = [queue("alice") for _ in range(3)]
    bob = queue("bob")
    assert store.claim("w1", 1).id == alice[0]  # alice's first job, the oldest
    assert store.claim("w2", 2).id == bob  # bob has none running: his job goes ahead of alice's backlog
    assert store.claim("w3", 3).id == alice[1]
    assert store.claim("w4", 4, max_running_per_owner=2) is None  # alice at the cap, nobody else queued
