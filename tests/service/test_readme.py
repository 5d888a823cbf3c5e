"""README.md's service examples: the ``fpmflow-client`` commands parse, every ``curl`` names a
route of the service's OpenAPI schema with its method and sends a valid job request, and the
Python client block runs as written against a real service (only the URL changed)."""

from __future__ import annotations

import json
import re

import pytest

from service.cases import JobCreate

from ..readme import blocks, shell_commands
from .conftest import Server

fc = pytest.importorskip("fpmflow_client")
from fpmflow_client import cli  # noqa: E402

CLIENT_BLOCKS = [b for b in blocks("python") if "fpmflow_client" in b]
README_URL = "http://127.0.0.1:8000"


def _request(argv: list[str]) -> tuple[str, str, str | None]:
    """(method, path without the query, JSON body) of a README ``curl`` command."""
    url = next(a for a in argv if a.startswith("$B"))
    body = argv[argv.index("--json") + 1] if "--json" in argv else None
    method = argv[argv.index("-X") + 1] if "-X" in argv else ("POST" if body else "GET")
    return method, url.removeprefix("$B").split("?")[0], body


def test_the_readme_has_the_examples_these_tests_cover():
    assert CLIENT_BLOCKS and shell_commands("fpmflow-client") and len(shell_commands("curl")) >= 8


@pytest.mark.parametrize("argv", shell_commands("fpmflow-client"), ids=" ".join)
def test_client_command_parses(argv):
    try:
        cli.build_parser().parse_args(argv)
    except SystemExit:
        pytest.fail(f"README: `fpmflow-client {' '.join(argv)}` is not a valid command line")


def test_curl_commands_name_routes_and_send_valid_jobs(shared_server: Server):
    paths = shared_server.client.get("/openapi.json").json()["paths"]
    routes = [(re.compile("^" + re.sub(r"\{[^}]+\}", "[^/]+", p) + "$"), {m.upper() for m in ops})
              for p, ops in paths.items()]
    for argv in shell_commands("curl"):
        method, path, body = _request(argv)
        concrete = path.replace("$ID", "0" * 32)
        assert any(rx.match(concrete) and method in methods for rx, methods in routes), f"README: {method} {path}"
        if body is not None and path.endswith("/v1/jobs"):
            JobCreate.model_validate(json.loads(body))


@pytest.mark.parametrize("code", CLIENT_BLOCKS, ids=[f"block{i}" for i in range(len(CLIENT_BLOCKS))])
def test_client_python_block_runs(code, shared_server: Server, tmp_path, monkeypatch):
    assert README_URL in code
    monkeypatch.chdir(tmp_path)
    exec(compile(code.replace(README_URL, shared_server.url), "README.md", "exec"), {"__name__": "__readme__"})
    assert (tmp_path / "out" / "results.vtkhdf").stat().st_size > 0 and (tmp_path / "out" / "results.pvd").is_file()
