"""Checkpoints and resume (fpm_core/checkpoint.py): a run killed anywhere continues to the same frames.

The reference is the same spec run once without interruption; "the same" is bitwise (every
kernel is deterministic, so a resumed run must not differ in a single bit; the issue asks for
≤ 1e-12 relative, bitwise where possible).
"""

import random
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numba
import numpy as np
import pytest

import fpm_core
from fpm_core.checkpoint import CHECKPOINT_NAME, read_checkpoint
from fpm_core.cli import main as cli_main
from fpm_core.spec import CaseSpec, CheckpointSpec, DensityReinitialisation, ParticleShifting

HELPER = Path(__file__).with_name("interrupted_run.py")
PHASES = ("step", "frame", "checkpoint", "renamed")
# events per run of the specs below, to draw kill points within: steps, dataset appends, checkpoints
EVENTS = {"step": 60, "frame": 300, "checkpoint": 10, "renamed": 10}


def with_output(spec: CaseSpec, **output) -> CaseSpec:
    return spec.model_copy(update={"output": spec.output.model_copy(update=output)})


def with_t_end(spec: CaseSpec, t_end: float) -> CaseSpec:
    return spec.model_copy(update={"time": spec.time.model_copy(update={"t_end": t_end})})


def dam_break_every_stabiliser() -> CaseSpec:
    """Moving particles, walls, free surface, Tait, wall force and all four stabilisers (69 steps)."""
    spec = fpm_core.preset("dam_break", resolution=10, t_end=0.5)
    stabilisers = spec.stabilisers.model_copy(update={
        "density_reinitialisation": DensityReinitialisation(every=4), "particle_shifting": ParticleShifting()})
    spec = spec.model_copy(update={"stabilisers": stabilisers})
    return with_output(spec, every=7, vtu=True, checkpoint=CheckpointSpec(every_steps=5, every_seconds=None))


def eulerian_cavity() -> CaseSpec:
    """Fixed particles (weights computed once), nested + direct viscous terms, a moving lid (64 steps)."""
    spec = fpm_core.preset("cavity", re=100.0, resolution=10)
    spec = with_t_end(spec, 64 * spec.time.dt)
    return with_output(spec, every=7, checkpoint=CheckpointSpec(every_steps=6, every_seconds=None))


def lagrangian_cavity() -> CaseSpec:
    """The transport velocity (its ṽ − v is state), the summation density, lattice walls with extrapolated
    velocities (64 steps)."""
    spec = fpm_core.preset("cavity", re=100.0, resolution=10, frame="lagrangian")
    spec = with_t_end(spec, 64 * spec.time.dt)
    return with_output(spec, every=7, checkpoint=CheckpointSpec(every_steps=6, every_seconds=None))


def assert_same_frames(out: Path, reference: Path) -> None:
    got, ref = fpm_core.Result.open(out), fpm_core.Result.open(reference)
    assert got.n_frames == ref.n_frames
    np.testing.assert_array_equal(got.steps, ref.steps)
    np.testing.assert_array_equal(got.times, ref.times)
    for name, values in ref.diagnostics.items():
        np.testing.assert_array_equal(got.diagnostics[name], values, err_msg=name)
    for k in range(ref.n_frames):
        a, b = got.frame(k), ref.frame(k)
        for name in b:
            scale = max(np.abs(b[name]).max(), 1e-300)
            relative = np.abs(a[name] - b[name]).max() / scale
            assert np.array_equal(a[name], b[name]), f"frame {k} {name}: max relative difference {relative:.3g}"
    assert got.metadata["status"] == "ok"


def assert_same_vtu_frames(out: Path, reference: Path) -> None:
    def entries(d):
        return [(e.get("timestep"), e.get("file")) for e in ET.parse(d / "results.pvd").iter("DataSet")]

    assert entries(out) == entries(reference)
    assert sorted(p.name for p in (out / "frames").glob("*.vtu")) == sorted(
        p.name for p in (reference / "frames").glob("*.vtu"))
    for _, file in entries(reference):
        a, b = meshio.read(out / file), meshio.read(reference / file)
        np.testing.assert_array_equal(a.points, b.points)
        for name in b.point_data:
            np.testing.assert_array_equal(a.point_data[name], b.point_data[name])


def run_helper(spec_file: Path, out: Path, *, resume: bool, kill: tuple[str, int] | None) -> int:
    command = [sys.executable, str(HELPER), str(spec_file), str(out)]
    command += ["--resume"] if resume else []
    command += ["--kill", kill[0], str(kill[1])] if kill else []
    return subprocess.run(command, capture_output=True, timeout=300).returncode


@pytest.mark.parametrize("make_spec, seed", [(dam_break_every_stabiliser, 13), (eulerian_cavity, 31),
                                             (lagrangian_cavity, 47)])
def test_run_killed_at_random_points_resumes_to_the_uninterrupted_frames(tmp_path, make_spec, seed):
    """SIGKILL mid-step, mid-frame, mid-checkpoint (temporary file written, not renamed) and
    just after a checkpoint, one after the other in a chain of resumed processes (kill points
    drawn at random, seeded), then resume to the end: every frame equals the uninterrupted run's."""
    spec = make_spec()
    reference = tmp_path / "reference"
    fpm_core.run(spec, reference)
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(spec.to_json())
    draw = random.Random(seed)
    kills = [(phase, draw.randint(1, EVENTS[phase] // 2)) for phase in draw.sample(PHASES, len(PHASES))]
    out = tmp_path / "out"
    for k, kill in enumerate(kills):
        returncode = run_helper(spec_file, out, resume=k > 0, kill=kill)
        assert returncode == -9, f"kill at {kill} (chain {kills}) did not happen: exit {returncode}"
    assert run_helper(spec_file, out, resume=True, kill=None) == 0
    assert not list(out.glob(".*.tmp")), "a temporary file was left behind by the finished run"
    assert_same_frames(out, reference)
    if spec.output.vtu:
        assert_same_vtu_frames(out, reference)


def test_the_pass_timer_is_not_checkpoint_state(tmp_path):
    # a checkpoint written before FlowSolver.pass_seconds existed must still resume (the 40 L/U Re 1000 run's)
    fpm_core.run(eulerian_cavity(), tmp_path)
    assert "pass_seconds" not in read_checkpoint(tmp_path).solver_state


def test_resume_continues_a_finished_run_to_a_later_t_end(tmp_path):
    """Raising t_end continues from the final checkpoint; the frames from there on are those of
    the longer run done at once, plus the earlier end's final frame."""
    spec = dam_break_every_stabiliser()
    longer = tmp_path / "longer"
    fpm_core.run(spec, longer)
    split = tmp_path / "split"
    first = fpm_core.run(with_t_end(spec, 0.23), split)  # 32 steps
    end_step = int(first.steps[-1])
    assert end_step % spec.output.every, "pick a t_end whose last step is not a frame step"
    result = fpm_core.run(spec, split, resume=True)
    ref = fpm_core.Result.open(longer)
    assert list(result.steps) == sorted({*ref.steps.tolist(), end_step})
    for k, step in enumerate(result.steps):
        if step != end_step:
            j = int(np.flatnonzero(ref.steps == step)[0])
            for name, values in ref.frame(j).items():
                np.testing.assert_array_equal(result.frame(k)[name], values, err_msg=f"step {step} {name}")
    assert result.metadata["resumed_at_step"] == end_step
    assert result.spec["time"]["t_end"] == spec.time.t_end


def test_resume_with_a_different_spec_is_refused_naming_the_difference(tmp_path):
    spec = dam_break_every_stabiliser()
    fpm_core.run(with_t_end(spec, 0.1), tmp_path)
    other = spec.model_copy(update={"fluid": spec.fluid.model_copy(update={"nu": 1e-6})})
    with pytest.raises(ValueError, match=r"fluid\.nu: 0\.0 → 1e-06"):
        fpm_core.run(other, tmp_path, resume=True)
    with pytest.raises(ValueError, match="t_end may only be raised"):
        fpm_core.run(with_t_end(spec, 0.05), tmp_path, resume=True)


def test_checkpoint_cadence_and_none(tmp_path, monkeypatch):
    """every_steps = 5 in a 28-step run: periodic checkpoints up to step 25, then the end's at
    28; a run shorter than its interval (the default 60 s) and checkpoint = null write none, and
    a resume then starts at t = 0; a fresh run removes an earlier run's checkpoint."""
    spec = dam_break_every_stabiliser()
    written = []
    monkeypatch.setattr(fpm_core.solver, "write_checkpoint", lambda out, c: written.append(c.step))
    fpm_core.run(with_t_end(spec, 0.2), tmp_path / "a")  # 28 steps
    assert written == [5, 10, 15, 20, 25, 28]
    monkeypatch.undo()
    fpm_core.run(with_t_end(spec, 0.2), tmp_path / "a")
    saved = read_checkpoint(tmp_path / "a")
    assert (saved.step, saved.frames) == (28, 5)  # frames at 0, 7, 14, 21, 28
    for cadence in (CheckpointSpec(), None):
        result = fpm_core.run(with_output(spec, checkpoint=cadence), tmp_path / "a", resume=cadence is None)
        assert not (tmp_path / "a" / CHECKPOINT_NAME).exists()
        assert "resumed_at_step" not in result.metadata
    with pytest.raises(ValueError, match="every_steps or every_seconds"):
        CheckpointSpec(every_steps=None, every_seconds=None)


def test_cli_resume(tmp_path, capsys):
    spec = dam_break_every_stabiliser()
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(with_t_end(spec, 0.1).to_json())
    assert cli_main(["run", str(spec_file), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    spec_file.write_text(spec.to_json())
    assert cli_main(["run", str(spec_file), "--out", str(tmp_path / "out"), "--quiet", "--resume"]) == 0
    assert fpm_core.Result.open(tmp_path / "out").metadata["resumed_at_step"] == 14
    spec_file.write_text(with_output(spec, every=3).to_json())
    assert cli_main(["run", str(spec_file), "--out", str(tmp_path / "out"), "--quiet", "--resume"]) == 2
    assert "output.every: 7 → 3" in capsys.readouterr().err


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs 2 Numba threads")
@pytest.mark.parametrize("make_spec", [dam_break_every_stabiliser, eulerian_cavity])
def test_frames_do_not_depend_on_the_thread_count(tmp_path, monkeypatch, make_spec):
    """What makes a resume on another worker (with other threads) bitwise: every parallel loop
    writes only its own rows, no parallel reduction; 2 threads give the frames of 1."""
    monkeypatch.setattr(fpm_core.solver, "PARALLEL_MIN_PARTICLES", 0)
    spec = make_spec()
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        fpm_core.run(spec, tmp_path / "one")
        numba.set_num_threads(2)
        fpm_core.run(spec, tmp_path / "two")
    finally:
        numba.set_num_threads(threads)
    assert_same_frames(tmp_path / "two", tmp_path / "one")
