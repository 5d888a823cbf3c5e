"""The ``fpmflow`` command line: messages, help, version, results, progress (main(argv) + capsys)."""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib.metadata import version
from pathlib import Path

import pytest

import service
from fpm_core import Progress, Result, preset_parameters, validation
from fpm_core.cli import build_parser, main

REPO = Path(__file__).resolve().parents[2]


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_an_unknown_set_key_names_it_and_lists_the_presets_parameters(tmp_path, capsys):
    assert main(["run", "cavity", "--set", "reynolds=100", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "reynolds" in err and "validation error" not in err.lower() and "pydantic" not in err
    assert all(name in err for name in preset_parameters("cavity")), err
    assert not list(tmp_path.iterdir())


def test_a_bad_value_is_one_line_naming_the_field(tmp_path, capsys):
    assert main(["run", "cavity", "--set", "time.t_end=-1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "fpmflow run: time.t_end: Input should be greater than 0 (got -1)"


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"fpmflow {version('fpmflow')}"


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_every_command_and_option_is_described(command, capsys):
    parser = _subparsers()[command]
    assert parser.description, command
    for action in parser._actions:
        assert action.help, f"fpmflow {command}: {action.dest} has no help"
    with pytest.raises(SystemExit):
        main([command, "--help"])
    assert "usage: fpmflow " + command in capsys.readouterr().out


def test_serve_and_bench_help_show_the_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["serve", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for default in ("127.0.0.1", "8000", "./fpmflow-data", "FPMFLOW_WORKERS"):
        assert default in text
    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: fpm)" in text and "(default: 100)" in text


def test_dam_break_writes_the_pvd_collection_of_its_vtu_frames(tmp_path, capsys):
    assert main(["run", "dam_break", "--set", "t_end=0.1", "--out", str(tmp_path), "--quiet"]) == 0
    result = Result.open(tmp_path)
    listed = [d.get("file") for d in ET.parse(tmp_path / "results.pvd").getroot().iter("DataSet")]
    assert result.n_frames >= 2 and listed == [f"frames/{k}.vtu" for k in range(result.n_frames)]
    assert all((tmp_path / name).stat().st_size > 0 for name in listed)


def _closed_pipe_run(argv: list[str], env: dict | None = None) -> subprocess.CompletedProcess:
    read, write = os.pipe()
    os.close(read)  # nobody reads: the first write of the command meets EPIPE
    try:
        return subprocess.run(argv, stdout=write, stderr=subprocess.PIPE, text=True, timeout=120, cwd=REPO,
                              env=env)
    finally:
        os.close(write)


def test_a_closed_output_pipe_ends_quietly():
    r = _closed_pipe_run([sys.executable, "-m", "fpm_core.cli", "presets"])
    assert (r.returncode, r.stderr) == (141, "")


def test_validate_prints_each_runs_label_and_its_step_progress(tmp_path, capsys, monkeypatch):
    high_re_seen = []

    def fake_report(out_dir, progress, high_re):
        high_re_seen.append(high_re)
        for index, label in ((1, "couette Re 0.1 FPM"), (2, "dam break SPH")):
            callback = progress(index, 2, label)  # None: no progress wanted
            if callback is not None:
                callback(Progress(step=50, n_steps=100, t=0.05, t_end=0.1, wall_s=1.0, eta_s=1.0, frames=2))
        return out_dir / "summary.md"

    monkeypatch.setattr(validation, "write_report", fake_report)
    assert main(["validate", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "[1/2] couette Re 0.1 FPM: step       50/100" in err and "[2/2] dam break SPH: step" in err
    assert main(["validate", "--out", str(tmp_path), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    assert main(["validate", "--out", str(tmp_path), "--quiet", "--high-re"]) == 0
    assert high_re_seen == [False, False, True]


@pytest.mark.slow  # 9 small runs: ~10 s on an idle machine, a minute on a loaded one
def test_the_report_numbers_its_runs_and_measures_the_cavitys_rms(tmp_path, monkeypatch):
    # Every run of write_report, at small sizes (10 across; the cavity and dam break briefly): the
    # report's plumbing, not its accuracy (that is tests/validation).
    real_channel, real_cavity, real_dam = validation.channel_case, validation.cavity_case, validation.dam_break_case
    real_vortex, real_drop = validation.taylor_green_case, validation.elliptical_drop_case
    monkeypatch.setattr(validation, "channel_case", lambda case, re, method, resolution, out_dir, **kw:
                        real_channel(case, re, method, 10, out_dir, **kw))
    monkeypatch.setattr(validation, "cavity_case", lambda method, resolution, out_dir, **kw:
                        real_cavity(method, 10, out_dir, t_end=0.02, **kw))
    monkeypatch.setattr(validation, "dam_break_case", lambda method, out_dir, **kw:
                        real_dam(method, out_dir, t_star_end=0.2, resolution=10, **kw))
    monkeypatch.setattr(validation, "taylor_green_case", lambda out_dir, progress=None, **kw:
                        real_vortex(out_dir, progress, **{**kw, "resolution": 10, "t_end": 0.05}))
    monkeypatch.setattr(validation, "elliptical_drop_case", lambda out_dir, progress=None, **kw:
                        real_drop(out_dir, progress, **{**kw, "resolution": 10, "t_end": 0.0005}))
    monkeypatch.setattr(validation, "LAGRANGIAN_CAVITY", (10, 2.1, 0.1))
    started, steps = [], set()

    def progress(index, total, label):
        started.append((index, total, label))
        return lambda p: steps.add(index) if p.step > 0 else None

    summary = validation.write_report(tmp_path, resolutions=(10, 12), methods=("fpm",), progress=progress)
    total = 4 + 2 + 3 + 2 + 1  # Figs. 3-6, two resolutions, Taylor–Green, the drop, the dam break; the cavity FPM,
    # CSPM; the Lagrangian cavity
    assert [(i, n) for i, n, _ in started] == [(i, total) for i in range(1, total + 1)]
    assert steps == set(range(1, total + 1))
    assert [label for *_, label in started][4:6] == ["cavity Re 1 FPM", "cavity Re 1 CSPM"]
    table = [line for line in summary.read_text().splitlines() if line.startswith("| cavity Re 1")]
    assert table and not any("nan" in line for line in table), table
    for line in table:  # the RMS over the centreline points cannot exceed their max
        max_pct, rms_pct = (float(v) for v in line.split("|")[5:7])
        assert 0 < rms_pct <= max_pct
    lagrangian = summary.read_text().split("## Lagrangian cavity")[1].splitlines()
    row = next(line for line in lagrangian if line.startswith("| 2.1 |"))
    assert "stopped" not in row and "nan" not in row and row.split("|")[6].strip() in ("yes", "no"), row


@pytest.mark.skipif(shutil.which("git") is None or not (REPO / ".git").exists(), reason="not a git checkout")
def test_the_service_data_dir_is_git_ignored():
    r = subprocess.run(["git", "check-ignore", "-q", "fpmflow-data/jobs.sqlite"], cwd=REPO)
    assert r.returncode == 0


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


def test_the_high_re_cavity_section_has_a_row_per_case(tmp_path, monkeypatch):
    # the plumbing of `fpmflow validate --high-re` at 12 across and 2 lid times (the accuracy: tests/stability)
    real_cavity = validation.cavity_case
    monkeypatch.setattr(validation, "cavity_case", lambda method, resolution, out_dir, re, t_end, **kw:
                        real_cavity(method, 12, out_dir, re=re, t_end=t_end / 20.0, **kw))
    started = []
    lines = validation._cavity_high_re_section(tmp_path, lambda label: started.append(label))
    rows = [line for line in lines if line.startswith("| 400 ") or line.startswith("| 1000 ")]
    assert started == ["cavity Re 400 FPM 64", "cavity Re 1000 FPM 100"]
    assert len(rows) == 2 and all("stopped" not in r and "nan" not in r for r in rows), rows
    u, v, without = (float(c) for c in rows[0].split("|")[4:7])
    assert 0 < without <= v and u > 0  # leaving a point out cannot raise the max
