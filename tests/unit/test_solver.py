"""The solver's machinery: leapfrog (Eqs. 22–24), only declared terms, mesh particles, errors."""

import numpy as np
import pytest

import fpm_core
from fpm_core import solver as solver_module
from fpm_core.scene import build_scene, mesh_particles
from fpm_core.spec import CaseSpec


def single_particle(**update) -> CaseSpec:
    tree = {
        "geometry": {"fluid": [{"origin": [0.0, 0.0], "size": [0.1, 0.1], "counts": [1, 1]}]},
        "fluid": {"rho0": 1000.0},
        "eos": {"kind": "tait", "sound_speed": 10.0},
        "body_force": [0.0, -9.81],
        "time": {"t_end": 0.2, "dt": 1e-3},
        "output": {"every": 50, "fields": [], "vtu": False},
    }
    tree.update(update)
    return CaseSpec.model_validate(tree)


def test_isolated_particle_falls_exactly_half_g_t_squared(tmp_path):
    # one particle, no neighbours: FPM's matrix is singular (fallback, no NaN) and the
    # leapfrog of Eqs. 22-24 integrates constant acceleration exactly
    result = fpm_core.run(single_particle(), tmp_path)
    assert result.n_frames == 5
    for i, t in enumerate(result.times):
        frame = result.frame(i)
        assert frame["position"][0, 1] == pytest.approx(0.05 - 0.5 * 9.81 * t * t, abs=1e-12)
        assert frame["velocity"][0, 1] == pytest.approx(-9.81 * t, abs=1e-12)
    assert set(result.frame(0)) == {"position", "velocity"}  # only the fields asked for
    assert result.diagnostics["fallback_count"][-1] == 1


def test_only_declared_terms_are_assembled(tmp_path, monkeypatch):
    def forbidden(*args):
        raise AssertionError("a term the scene did not declare was computed")

    for name in ("_viscous_pass", "wall_pressure", "_pair_pass"):
        monkeypatch.setattr(solver_module, name, forbidden)
    fpm_core.run(single_particle(), tmp_path)  # inviscid, no walls


def test_fixed_dt_above_stability_limit_is_refused(tmp_path):
    with pytest.raises(ValueError, match="acoustic stability limit"):
        fpm_core.run(single_particle(time={"t_end": 1.0, "dt": 0.5}), tmp_path)


def test_run_error_names_step_time_reason_and_keeps_frames(tmp_path):
    # a fluid column released inside a tiny domain box: it falls out of the domain
    spec = single_particle(time={"t_end": 5.0, "dt": 1e-3}, output={"every": 100, "fields": [], "vtu": False})
    with pytest.raises(fpm_core.RunError, match=r"step \d+ \(t = .* s\): particles left the domain") as err:
        fpm_core.run(spec, tmp_path)
    assert err.value.particles == [0]
    result = fpm_core.Result.open(tmp_path)
    assert result.n_frames >= 2 and result.metadata["status"] == "failed"
    assert result.steps[-1] == err.value.step  # the offending state is the last frame


def test_progress_is_reported_and_can_stop_a_run(tmp_path):
    seen = []

    def progress(p):
        seen.append(p)
        if p.step >= 100:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fpm_core.run(single_particle(time={"t_end": 1.0, "dt": 1e-3}), tmp_path, progress=progress)
    assert seen[0].step == 0 and seen[-1].step >= 100 and seen[-1].n_steps == 1000
    assert fpm_core.Result.open(tmp_path).n_frames >= 2


def test_mesh_particles_at_cell_centres_with_cell_areas(tmp_path):
    meshio = pytest.importorskip("meshio")
    points = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]], dtype=float)
    cells = [("quad", np.array([[0, 1, 4, 3]])), ("triangle", np.array([[1, 2, 5], [1, 5, 4]]))]
    path = tmp_path / "m.vtu"
    meshio.write(path, meshio.Mesh(np.column_stack([points, np.zeros(6)]), cells))
    x, area = mesh_particles(str(path))
    np.testing.assert_allclose(x, [[0.5, 0.5], [5 / 3, 1 / 3], [4 / 3, 2 / 3]])
    np.testing.assert_allclose(area, [1.0, 0.5, 0.5])
    spec = single_particle(geometry={"fluid": [{"kind": "mesh", "path": str(path)}]})
    scene = build_scene(spec)
    assert scene.fluid_count == 3 and np.allclose(scene.volume, [1.0, 0.5, 0.5])


def test_a_periodic_box_within_twice_the_kernel_support_is_refused(tmp_path):
    # 8 across: the periodic length 4 dx is below 2 × 2h = 4.4 dx, so a particle would see two images
    spec = fpm_core.preset("poiseuille", resolution=40)
    tree = spec.model_dump(mode="json")
    tree["geometry"]["periodic"][0] = [0.0, 4 * 2.5e-5]
    tree["geometry"]["fluid"][0]["size"][0] = 4 * 2.5e-5
    tree["geometry"]["fluid"][0]["counts"][0] = 4
    short = fpm_core.CaseSpec.model_validate(tree)
    with pytest.raises(ValueError, match="twice the kernel support"):
        fpm_core.case_size(short)
    with pytest.raises(ValueError, match="twice the kernel support"):
        fpm_core.run(short, tmp_path)
    with pytest.raises(ValueError, match="even number >= 10"):
        fpm_core.preset("poiseuille", resolution=8)
    assert fpm_core.case_size(fpm_core.preset("poiseuille", resolution=10)).particles == 60


def test_a_mesh_fluid_starts_hydrostatic_from_its_highest_node(tmp_path):
    meshio = pytest.importorskip("meshio")
    points = np.array([[0, 0], [1, 0], [0, 1], [1, 1], [0, 2], [1, 2]], dtype=float) * 0.1
    cells = [("quad", np.array([[0, 1, 3, 2], [2, 3, 5, 4]]))]
    path = tmp_path / "m.vtu"
    meshio.write(path, meshio.Mesh(np.column_stack([points, np.zeros(6)]), cells))
    spec = single_particle(geometry={"fluid": [{"kind": "mesh", "path": str(path), "hydrostatic": True}]})
    scene = build_scene(spec)
    np.testing.assert_allclose(scene.depth, [0.15, 0.05])
    solver = solver_module.FlowSolver(spec, scene, 1e-3)
    p = solver.pressure(solver.rho[:2])
    from fpm_core.physics import hydrostatic_pressure
    np.testing.assert_allclose(p, hydrostatic_pressure(np.array([0.15, 0.05]), 9.81, 1000.0, 10.0, 7.0, True),
                               rtol=1e-12)
    assert 1000.0 * 9.81 * 0.15 < p[0] < 1.01 * 1000.0 * 9.81 * 0.15  # ρ0 g d, and more: the fluid is compressed
    np.testing.assert_allclose(solver.mass, solver.rho[:2] * scene.volume[:2])


def test_wall_spacing_off_the_fluid_spacing_warns_and_a_gap_beyond_the_support_is_refused():
    def with_wall(count):
        return single_particle(geometry={
            "fluid": [{"origin": [0.0, 0.0], "size": [0.1, 0.1], "counts": [1, 1]}],
            "walls": [{"start": [0.0, -0.05], "end": [1.0, -0.05], "count": count}]})

    build_scene(with_wall(10))  # spacing 0.1 = dx: silent
    with pytest.warns(UserWarning, match=r"walls.0: particle spacing 0.125 m differs .* by 25 %"):
        build_scene(with_wall(8))
    with pytest.raises(ValueError, match="kernel support"):
        build_scene(with_wall(4))  # 0.25 m >= 2h = 0.22 m


def test_a_particle_through_a_wall_stops_the_run(tmp_path):
    # the check sees a step across a wall segment, well inside the domain box (which "left the domain" needs)
    spec = single_particle(geometry={
        "fluid": [{"origin": [0.45, 0.0], "size": [0.1, 0.1], "counts": [1, 1]}],
        "walls": [{"start": [0.0, -0.5], "end": [1.0, -0.5], "count": 10}]})
    solver = solver_module.FlowSolver(spec, build_scene(spec), 1e-3)
    solver.x[0] = [0.5, -0.4]
    solver.check_walls()  # moved, but on the fluid's side
    solver.x[0] = [0.5, -0.6]
    solver.check()  # inside the domain box
    with pytest.raises(fpm_core.RunError, match="crossed a wall") as err:
        solver.check_walls()
    assert err.value.particles == [0]


def test_free_slip_walls_take_the_tangential_fluid_velocity():
    rng = np.random.default_rng(8)
    nf, nw = 30, 12
    x = np.vstack([rng.random((nf, 2)) * [1.0, 0.3] + [0.0, 0.05], np.column_stack([np.linspace(0, 1, nw),
                                                                                     np.zeros(nw)])])
    v = np.vstack([rng.normal(size=(nf, 2)), np.zeros((nw, 2))])
    prescribed = np.tile([0.5, 0.2], (nw, 1))
    tangent = np.tile([np.sqrt(0.5), np.sqrt(0.5)], (nw, 1))  # any unit vector: the formula, not the geometry
    free = np.arange(nw) % 2 == 0
    from fpm_core.kernels import SUPPORT, kernel_value
    from fpm_core.neighbours import _build
    from fpm_core.physics import wall_velocity
    h = 0.25
    start, index = _build(x, np.full(len(x), SUPPORT * h), np.zeros(2), np.zeros(2), nf)
    weight = np.array([float(kernel_value(np.array([np.linalg.norm(x[j] - x[i])]), h, 2)[0]) if j < nf else 0.0
                       for i in range(len(x)) for j in index[start[i]:start[i + 1]]]) * 0.01
    wall_velocity(start, index, weight, nf, prescribed, tangent, free, v)
    for row in range(nw):
        w = nf + row
        js = index[start[w]:start[w + 1]]
        ws = weight[start[w]:start[w + 1]]
        expected = prescribed[row].copy()
        if free[row] and ws.sum() > 0:
            mean = (ws[:, None] * v[js]).sum(axis=0) / ws.sum()
            expected += ((mean - prescribed[row]) @ tangent[row]) * tangent[row]
        np.testing.assert_allclose(v[w], expected, rtol=1e-12)
    assert not np.allclose(v[nf:][free], prescribed[free])
