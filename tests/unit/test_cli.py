"""``fpmflow serve`` hands its executor flags to the service settings."""

import pytest

import service
from fpm_core.cli import main


def test_serve_passes_executor_and_scheduler(monkeypatch):
    seen = {}
    monkeypatch.setattr(service, "serve", lambda **kw: seen.update(kw))
    assert main(["serve", "--executor", "dask", "--scheduler", "tcp://10.0.0.5:8786", "--workers", "2"]) == 0
    assert seen["executor"] == "dask" and seen["scheduler"] == "tcp://10.0.0.5:8786" and seen["workers"] == 2
    assert main(["serve"]) == 0 and seen["executor"] is None  # None: from FPMFLOW_EXECUTOR, else local


def test_dask_executor_needs_a_scheduler():
    from service.settings import load_settings

    with pytest.raises(ValueError, match="needs the scheduler's address"):
        load_settings(executor="dask")
    assert load_settings().executor == "local"
