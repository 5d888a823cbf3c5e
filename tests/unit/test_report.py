"""StudySpec, study_size and the structured progress of speed_vs_error."""

from __future__ import annotations

import csv
import math

import pytest
from pydantic import ValidationError

from fpm_core import case_size, preset
from fpm_core.report import (
    CASES,
    CAVITY_RESOLUTIONS,
    CHANNEL_RESOLUTIONS,
    METHODS,
    StudyProgress,
    StudySpec,
    speed_vs_error,
    study_size,
)


def test_defaults_are_the_module_defaults():
    spec = StudySpec()
    assert spec.case_list() == list(CASES)
    assert tuple(spec.methods) == METHODS
    assert tuple(spec.channel_resolutions) == CHANNEL_RESOLUTIONS
    assert tuple(spec.cavity_resolutions) == CAVITY_RESOLUTIONS


def test_study_size_counts_runs_and_particle_steps_with_case_size():
    size = study_size(StudySpec())
    assert size.runs == 2 * 4 * 4 + 4 * 3 == len(size.items)
    spec = preset("poiseuille", re=0.1, resolution=80)
    big = case_size(spec)
    assert size.particles == big.particles and size.steps == big.steps
    assert size.particle_steps == sum(i.particles * i.steps for i in size.items)

    one = study_size(StudySpec(cases=["cavity"], methods=["sph"], cavity_resolutions=[12]))
    cav = case_size(preset("cavity", method="sph", resolution=12))
    assert (one.runs, one.particles, one.steps, one.particle_steps) == (1, cav.particles, cav.steps,
                                                                        cav.particles * cav.steps)
    assert one.items[0].label == "cavity sph 12" and one.items[0].re == 1.0


@pytest.mark.parametrize("fields,loc", [
    ({"cases": ["dam_break"]}, ("cases", 0)),
    ({"cases": []}, ("cases",)),
    ({"methods": ["fpm", "fpm"]}, ("methods",)),
    ({"channel_resolutions": [10, 7]}, ("channel_resolutions", 1)),
    ({"cavity_resolutions": [3]}, ("cavity_resolutions", 0)),
    ({"cavity_resolutions": [161]}, ("cavity_resolutions", 0)),
    ({"t_end": 0.1}, ("t_end",)),
])
def test_invalid_studies(fields, loc):
    with pytest.raises(ValidationError) as exc:
        StudySpec(**fields)
    assert loc in [e["loc"] for e in exc.value.errors()]


def test_speed_vs_error_reports_structured_progress(tmp_path):
    events: list[StudyProgress] = []
    summary = speed_vs_error(tmp_path, [("poiseuille", 0.1)], ["fpm"], [10], [10], progress=events.append)
    assert summary == tmp_path / "summary.md" and summary.is_file()
    assert (tmp_path / "pareto.png").read_bytes()[:4] == b"\x89PNG"
    first, last = events[0], events[-1]
    assert (first.runs_done, first.runs_total, first.run, first.row, first.t) == (0, 1, None, None, 0.0)
    assert last.runs_done == 1 and last.row is not None and last.t == last.t_end == 0.5
    assert last.label == "poiseuille fpm 10" and str(last).startswith("poiseuille fpm 10: StudyRow(")
    during = [e for e in events if e.run is not None]
    assert during and all(e.runs_done == 0 and e.t == e.run.t for e in during)
    assert all(e.eta_s is None or e.eta_s >= 0 for e in events)
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert len(rows) == 1 and math.isfinite(float(rows[0]["max_error_pct"]))


def _stop_during_the_second_run(out_dir):
    """A Poiseuille study of two runs whose progress callback raises once the second run has started."""
    class Stop(Exception):
        pass

    def progress(p: StudyProgress) -> None:
        if p.runs_done == 1 and p.run is not None and p.run.step > 0:
            raise Stop

    with pytest.raises(Stop):
        speed_vs_error(out_dir, [("poiseuille", 0.1)], ["fpm"], [10, 12], [10], progress=progress)


def test_an_exception_from_progress_stops_the_study_and_keeps_finished_rows(tmp_path):
    _stop_during_the_second_run(tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert [r["resolution"] for r in rows] == ["10"]
    assert not (tmp_path / "summary.md").exists()
    assert (tmp_path / "runs" / "poiseuille_fpm_12" / "results.vtkhdf").is_file()


def test_taylor_green_is_an_optional_study_case_with_its_own_resolutions():
    from fpm_core.report import resolution_field

    default = StudySpec()
    assert "taylor_green" not in default.cases
    size = study_size(StudySpec(cases=["taylor_green"], methods=["fpm-dl"], vortex_resolutions=[20, 40]))
    assert [(r.resolution, r.particles, r.t_end) for r in size.items] == [(20, 400, 2.0), (40, 1600, 2.0)]
    assert resolution_field("taylor_green") == "vortex_resolutions"
    with pytest.raises(ValidationError):
        StudySpec(cases=["taylor_green"], vortex_resolutions=[5])


def test_a_resumed_study_keeps_the_rows_it_had(tmp_path):
    """A study stopped after its first run, resumed: that run is not run again (its row is read
    back from results.csv exactly), the second is, and the report has both."""
    _stop_during_the_second_run(tmp_path)
    kept = (tmp_path / "results.csv").read_text().splitlines()[1]
    events: list[StudyProgress] = []
    speed_vs_error(tmp_path, [("poiseuille", 0.1)], ["fpm"], [10, 12], [10], progress=events.append, resume=True)
    assert {e.label for e in events if e.run is not None} == {"poiseuille fpm 12"}  # only the second ran
    lines = (tmp_path / "results.csv").read_text().splitlines()
    assert lines[1] == kept and len(lines) == 3
    assert (tmp_path / "summary.md").is_file()
