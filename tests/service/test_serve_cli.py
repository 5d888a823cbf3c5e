"""``fpmflow serve`` as a new user meets it."""

from __future__ import annotations

import os
import subprocess
import sys

from .conftest import REPO, free_port


def test_a_second_service_on_the_same_data_dir_says_so_in_one_line(make_server):
    first = make_server(workers=0)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    r = subprocess.run([sys.executable, "-m", "fpm_core.cli", "serve", "--data-dir", str(first.data_dir),
                        "--port", str(free_port()), "--workers", "0"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"fpmflow serve: another fpmflow service (pid {first.proc.pid}) is using {first.data_dir}; "
        "stop it, or give this one another --data-dir"], r.stderr
    assert first.client.get("/healthz").status_code == 200  # the first one is unharmed
