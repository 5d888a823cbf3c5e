"""The timing machinery of benchmarks/pysph_compare.py (issue 14): PySPH's environment, interleaving, ratios."""

import importlib.util
import sys
from pathlib import Path

import pytest

import fpm_core

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "pysph_compare.py"


@pytest.fixture(scope="module")
def compare():
    spec = importlib.util.spec_from_file_location("pysph_compare", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the script is executed
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


def test_pysph_gets_no_variable_that_importing_fpm_core_added(compare, monkeypatch):
    monkeypatch.setattr(fpm_core, "ENVIRONMENT_SET_ON_IMPORT", {"OMP_WAIT_POLICY": "PASSIVE"})
    monkeypatch.setenv("OMP_WAIT_POLICY", "PASSIVE")
    monkeypatch.setenv("PYTHONPATH", "/somewhere")
    env = compare.pysph_env(2)
    assert "OMP_WAIT_POLICY" not in env and "PYTHONPATH" not in env
    assert env["OMP_NUM_THREADS"] == "2"


def test_pysph_keeps_what_the_user_set(compare, monkeypatch):
    monkeypatch.setattr(fpm_core, "ENVIRONMENT_SET_ON_IMPORT", {})  # the user's environment had it already
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    assert compare.pysph_env(1)["OMP_WAIT_POLICY"] == "ACTIVE"


def _job(compare, code, threads, walls, calls):
    walls = iter(walls)

    def run():
        calls.append((code, threads))
        return {"fluid_particles": 100, "total_particles": 120, "steps": 10, "wall_s": next(walls)}

    return compare.Job(code, "m", threads, run)


def test_rounds_alternate_direction_and_ratios_are_taken_within_each_round(compare):
    calls = []
    jobs = [_job(compare, "PySPH", 1, [2.0, 4.0, 2.0], calls), _job(compare, "PySPH", 2, [1.0, 8.0, 8.0], calls),
            _job(compare, "fpmflow", 1, [0.5, 0.5, 1.0], calls)]
    rows = compare.interleaved(jobs, 3)
    forwards = [("PySPH", 1), ("PySPH", 2), ("fpmflow", 1)]
    assert calls == forwards + forwards[::-1] + forwards
    assert [r["round"] for r in rows[2]] == [0, 1, 2]
    # same thread count: against the 1-thread PySPH job of the same round (walls 2, 4, 2)
    assert compare.ratios_per_round(jobs, rows, 2) == pytest.approx([4.0, 8.0, 2.0])
    # any thread count: against the fastest PySPH run of the round (walls 1, 4, 2)
    assert compare.ratios_per_round(jobs, rows, 2, same_threads=False) == pytest.approx([2.0, 8.0, 2.0])
    assert compare.ratios_per_round(jobs, rows, 0) == []
    table = compare.timing_table(jobs, rows)
    assert "| fpmflow | m | 100 | 120 | 10 | 1 | 0.5 (0.5–1) |" in table


def test_pysph_cavity_frames_are_probed_as_ours(compare, tmp_path):
    """pysph_cavity_profiles reads the driver's npz (fluid and solid arrays per frame, PySPH's unit cavity) and
    probes it with validation.centreline_profiles: a linear velocity u = 0.2 + 0.5 y, v = −0.3 x on a lattice is
    reproduced exactly at the reference's points (FPM's first-order consistency), for every frame."""
    import numpy as np

    n = 16
    dx = 1.0 / n
    axis = np.arange(-3 * dx - dx / 2, 1.0 + 3 * dx + dx / 2 + 1e-12, dx)
    x, y = (a.ravel() for a in np.meshgrid(axis, axis))
    inside = (x > 0) & (x < 1) & (y > 0) & (y < 1)
    frames = {"frames": np.array(2)}
    for k in range(2):
        frames[f"t_{k}"] = np.array(8.0 + k)
        for name, part in (("fluid", inside), ("solid", ~inside)):
            frames.update({f"{name}_x_{k}": x[part], f"{name}_y_{k}": y[part],
                           f"{name}_u_{k}": 0.2 + 0.5 * y[part], f"{name}_v_{k}": -0.3 * x[part],
                           f"{name}_m_{k}": np.full(part.sum(), dx * dx), f"{name}_rho_{k}": np.ones(part.sum())})
    np.savez(tmp_path / "frames.npz", **frames)
    times, profiles = compare.pysph_cavity_profiles(tmp_path / "frames.npz", n)
    assert times.tolist() == [8.0, 9.0] and len(profiles) == 2
    (cu, u), (cv, v) = profiles[1].values()
    np.testing.assert_allclose(u, 0.2 + 0.5 * cu, atol=1e-10)
    np.testing.assert_allclose(v, -0.3 * cv, atol=1e-10)
