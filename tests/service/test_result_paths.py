"""Only a job's own artifacts are served: traversal, encoded slashes, absolute paths,
symlinks and unknown ids all get a 404 problem (requests sent raw, so no client normalises
the path first)."""

from __future__ import annotations

import http.client
import os

import pytest

from .conftest import TINY, Server

SECRET = b"not-a-result-file"


@pytest.fixture(scope="module")
def jobs(shared_server: Server):
    a = shared_server.wait_state(shared_server.submit(TINY)["id"], "succeeded")
    b = shared_server.wait_state(shared_server.submit(TINY)["id"], "succeeded")
    frames = shared_server.data_dir / "jobs" / a["id"] / "frames"
    # Planted by "someone" on the server: none of these may be served.
    (shared_server.data_dir / "secret.vtu").write_bytes(SECRET + b"</VTKFile>")
    os.symlink(shared_server.data_dir / "secret.vtu", frames / "5.vtu")
    os.symlink("/etc/passwd", frames / "6.vtu")
    (frames / "7.vtu").mkdir()
    (frames / "8.vtu").write_bytes(b"<VTKFile> torn, never closed")
    return a["id"], b["id"]


def raw_get(server: Server, target: str) -> tuple[int, dict, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    try:
        conn.putrequest("GET", target, skip_host=False, skip_accept_encoding=True)
        conn.endheaders()
        r = conn.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
    finally:
        conn.close()


def assert_404(server: Server, target: str) -> None:
    status, headers, body = raw_get(server, target)
    assert status == 404, (target, status, body[:200])
    assert headers["content-type"].startswith("application/problem+json"), target
    assert SECRET not in body and b"root:" not in body and b"SQLite format" not in body


TRAVERSALS = [
    "{a}/results/../../../../etc/passwd",
    "{a}/results/frames/../../../jobs.sqlite",
    "{a}/results/frames/../results.vtkhdf",
    "{a}/results/frames/..%2F..%2F..%2Fjobs.sqlite",
    "{a}/results/frames/%2e%2e%2f%2e%2e%2fsecret.vtu",
    "{a}/results/frames/%2E%2E/0.vtu",
    "{a}/results/%2Fetc%2Fpasswd",
    "{a}/results//etc/passwd",
    "{a}/results/frames//etc/passwd",
    "{a}/results/frames/%2Fetc%2Fpasswd",
    "{a}/results/frames/..\\..\\secret.vtu",
    "{a}/results/frames/..%5C..%5Csecret.vtu",
    "{a}/results/frames/0.vtu%00",
    "{a}/results/frames/0.vtu%00.png",
    "{a}/results/frames/-1.vtu",
    "{a}/results/frames/00.vtu",
    "{a}/results/frames/1e0.vtu",
    "{a}/results/frames/0.VTU",
    "{a}/results/frames/%EF%BC%90.vtu",  # a full-width digit zero
    "{a}/results/frames/0",
    "{a}/results/frames/",
    "{a}/results/frames/5.vtu",  # symlink to a file outside
    "{a}/results/frames/6.vtu",  # symlink to /etc/passwd
    "{a}/results/frames/7.vtu",  # a directory
    "{a}/results/frames/8.vtu",  # a torn (incomplete) frame
    "{a}/results/results.vtkhdf/../../{b}/results/results.vtkhdf",
    "{a}/results/jobs.sqlite",
    "{a}/results/service.lock",
    "{a}/results/runs.log",
    "{a}%2F..%2F{b}/results/results.vtkhdf",
    "..%2F{a}/results/results.vtkhdf",
    "{a}/../{b}/results/results.vtkhdf",
    "%2e%2e/results/results.vtkhdf",
    "{a}xx/results/results.vtkhdf",
    "{upper}/results/results.vtkhdf",
    "00000000000000000000000000000000/results/results.vtkhdf",
    "00000000000000000000000000000000/results/frames/0.vtu",
    "00000000000000000000000000000000/results/vtu.zip",
    "00000000000000000000000000000000/results",
]


@pytest.mark.parametrize("template", TRAVERSALS)
def test_traversal_and_unknown_ids_are_404(shared_server: Server, jobs, template):
    a, b = jobs
    assert_404(shared_server, "/v1/jobs/" + template.format(a=a, b=b, upper=a.upper()))


@pytest.mark.parametrize("target", ["/etc/passwd", "//etc/passwd", "/v1/jobs/../../etc/passwd",
                                    "/../jobs.sqlite", "/v1/%2e%2e/%2e%2e/etc/passwd"])
def test_paths_outside_the_api_are_404(shared_server: Server, target):
    assert_404(shared_server, target)


def test_absolute_form_request_target(shared_server: Server, jobs):
    a, _ = jobs
    assert_404(shared_server, f"http://127.0.0.1:{shared_server.port}/v1/jobs/{a}/results/../../../etc/passwd")


def test_the_real_artifacts_are_served(shared_server: Server, jobs):
    a, b = jobs
    for job in (a, b):
        for name in ("results.vtkhdf", "frames/0.vtu", "frames/1.vtu", "results.pvd", "vtu.zip"):
            status, _, body = raw_get(shared_server, f"/v1/jobs/{job}/results/{name}")
            assert status == 200 and body, (job, name)
    # the planted files are not listed either
    status, _, body = raw_get(shared_server, f"/v1/jobs/{a}/results")
    assert status == 200 and b"5.vtu" not in body and b"6.vtu" not in body and b"8.vtu" not in body
