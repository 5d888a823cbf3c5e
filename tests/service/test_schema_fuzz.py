"""Schemathesis over the OpenAPI document, against a real ``python -m service`` (issue 10,
"Fuzzing in CI"): every operation gets generated requests (coverage, fuzzing and stateful
phases, the documented examples first); no answer may be a 5xx, and every status code,
content type, header and body must be the one the document gives for it.

No solver runs: the service's job functions are ``tests.service.fake_jobs.instant_case`` /
``instant_study`` (they write stand-in result files at once), so the stateful phase can
follow POST /v1/jobs to real results, ranges and deletions. Bounded for the default test
run: a fixed seed, ``EXAMPLES`` cases per operation and phase, ``STATEFUL_STEPS`` steps per
scenario (measured 80 s on the shared 2-core machine), and a hard timeout. A longer hunt
by hand: ``st run http://127.0.0.1:8000/openapi.json --checks all -n 500`` against a server
started the same way.

Not asserted: ``positive_data_acceptance`` (a schema-valid body may still be refused: equal
x/y spacing, the size limits, even channel resolutions cannot be written in JSON Schema), and
``ensure_resource_availability``, which takes every route under a created job's Location for
one of its resources: a study job has no results.vtkhdf, results.pvd or vtu.zip (404 by
design, test_openapi_drift.py), nor a case job the study's files.
"""

from __future__ import annotations

import subprocess
import sys

from .conftest import Server

SEED = 20261217
EXAMPLES = 25
STATEFUL_STEPS = 10
CHECKS = ["not_a_server_error", "status_code_conformance", "content_type_conformance",
          "response_headers_conformance", "response_schema_conformance", "negative_data_rejection",
          "unsupported_method", "allow_header_conformance", "use_after_free"]


def test_schemathesis_finds_nothing(tmp_path):
    server = Server(tmp_path / "data", workers=1, env={
        "FPMFLOW_JOB_FUNCTION": "tests.service.fake_jobs:instant_case",
        "FPMFLOW_STUDY_FUNCTION": "tests.service.fake_jobs:instant_study",
        "FPMFLOW_POLL_INTERVAL_S": "0.05"}).start()
    config = tmp_path / "schemathesis.toml"
    config.write_text(f"[phases.stateful]\nmax-steps = {STATEFUL_STEPS}\n")
    try:
        run = subprocess.run(
            [sys.executable, "-m", "schemathesis.cli", "--config-file", str(config), "run",
             f"{server.url}/openapi.json", "--checks", ",".join(CHECKS), "--max-examples", str(EXAMPLES),
             "--seed", str(SEED), "--workers", "1", "--request-timeout", "30", "--generation-database", "none",
             "--no-color"],
            cwd=tmp_path, capture_output=True, text=True, timeout=400)
    finally:
        server.stop()
    report = run.stdout[-15000:] + run.stderr[-3000:]
    assert run.returncode == 0, f"schemathesis exit {run.returncode}:\n{report}\n--- service log ---\n{server.log()}"
    assert "Test cases:" in run.stdout and " passed" in run.stdout, report
    assert "Internal server error" not in server.log() and "Traceback" not in server.log(), server.log()
