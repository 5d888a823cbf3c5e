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


def test_free_slip_walls_take_the_tangential_fluid_velocity_and_extrapolated_no_slip_walls_its_mirror():
    """Free slip: the fluid's tangential velocity; no_slip_extrapolated: 2 v_wall − the fluid's (Adami et al.
    2012, Eqs. 22-23), both from the fluid's W ΔV-weighted mean velocity around the wall particle."""
    rng = np.random.default_rng(8)
    nf, nw = 30, 12
    x = np.vstack([rng.random((nf, 2)) * [1.0, 0.3] + [0.0, 0.05], np.column_stack([np.linspace(0, 1, nw),
                                                                                     np.zeros(nw)])])
    v = np.vstack([rng.normal(size=(nf, 2)), np.zeros((nw, 2))])
    prescribed = np.tile([0.5, 0.2], (nw, 1))
    tangent = np.tile([np.sqrt(0.5), np.sqrt(0.5)], (nw, 1))  # any unit vector: the formula, not the geometry
    free = np.arange(nw) % 3 == 0
    mirrored = np.arange(nw) % 3 == 1
    from fpm_core.kernels import SUPPORT, kernel_value
    from fpm_core.neighbours import _build
    from fpm_core.physics import wall_velocity
    h = 0.25
    start, index = _build(x, np.full(len(x), SUPPORT * h), np.zeros(2), np.zeros(2), nf)
    weight = np.array([float(kernel_value(np.array([np.linalg.norm(x[j] - x[i])]), h, 2)[0]) if j < nf else 0.0
                       for i in range(len(x)) for j in index[start[i]:start[i + 1]]]) * 0.01
    wall_velocity(start, index, weight, nf, prescribed, tangent, free, mirrored, v)
    for row in range(nw):
        w = nf + row
        js = index[start[w]:start[w + 1]]
        ws = weight[start[w]:start[w + 1]]
        expected = prescribed[row].copy()
        if free[row] and ws.sum() > 0:
            mean = (ws[:, None] * v[js]).sum(axis=0) / ws.sum()
            expected += ((mean - prescribed[row]) @ tangent[row]) * tangent[row]
        if mirrored[row] and ws.sum() > 0:
            expected = 2.0 * prescribed[row] - (ws[:, None] * v[js]).sum(axis=0) / ws.sum()
        np.testing.assert_allclose(v[w], expected, rtol=1e-12)
    assert not np.allclose(v[nf:][free], prescribed[free])
    assert not np.allclose(v[nf:][mirrored], prescribed[mirrored])
    plain = ~(free | mirrored)
    np.testing.assert_array_equal(v[nf:][plain], prescribed[plain])


@pytest.mark.parametrize("eos", ["linear", "tait"])
@pytest.mark.parametrize("scene", ["free_square", "channel_between_wall_rows"])
def test_symmetric_sph_where_a_support_is_cut_feels_no_background_pressure(eos, scene):
    # water at rest at ρ0, no gravity: Dv/Dt = 0 everywhere. The symmetric form is not invariant to a
    # constant p, and Eq. 26's p(ρ0) = c² ρ0 (484 kPa here) pushed particles out of a free surface
    # (8.7e3 m/s²; a disc in a tank left the domain in 21 steps) or into a single wall row (a channel at
    # rest stopped in 19 steps): it takes p − p(ρ0)
    fluid = {"origin": [0.0, 0.0], "size": [0.4, 0.4], "counts": [8, 8]}
    update = {"free_square": {"geometry": {"fluid": [fluid]}, "free_surface": {"threshold": 0.65}},
              "channel_between_wall_rows": {"geometry": {
                  "fluid": [fluid], "periodic": [[0.0, 0.4], None],
                  "walls": [{"start": [0.0, 0.0], "end": [0.4, 0.0], "count": 8},
                            {"start": [0.0, 0.4], "end": [0.4, 0.4], "count": 8}]}}}[scene]
    spec = single_particle(eos={"kind": eos, "sound_speed": 22.0}, body_force=[0.0, 0.0],
                           discretisation={"method": "sph", "sph_pressure": "symmetric", "h_over_dx": 1.3}, **update)
    solver = solver_module.FlowSolver(spec, build_scene(spec), 1e-4)
    assert solver.plan.symmetric_gauge == (eos == "linear")
    _, dv = solver.derivatives(solver.x, solver.v, solver.rho)
    assert solver.surface.sum() == (28 if scene == "free_square" else 0)  # the outer ring
    assert np.abs(dv).max() < 1e-9 * 22.0**2 / 0.05  # round-off of c²/dx


def _water_layer(condition: str) -> solver_module.FlowSolver:
    """A hand-built 12×6 layer of water at rest on a floor of three wall rows (open ends), SPH with the symmetric
    pressure term, Tait, gravity, free surface at coverage < 0.65 with the given condition; before its
    first step."""
    dx = 0.1
    spec = CaseSpec.model_validate({
        "geometry": {"fluid": [{"origin": [0.0, 0.0], "size": [1.2, 0.6], "counts": [12, 6], "hydrostatic": True}],
                     "walls": [{"start": [-0.3, -(r + 0.5) * dx], "end": [1.5, -(r + 0.5) * dx], "count": 18}
                               for r in range(3)]},
        "fluid": {"rho0": 1000.0},
        "eos": {"kind": "tait", "sound_speed": 25.0},
        "body_force": [0.0, -9.81],
        "free_surface": {"threshold": 0.65, "condition": condition},
        "stabilisers": {"tensile_clamp": True},
        "discretisation": {"method": "sph", "sph_pressure": "symmetric", "h_over_dx": 1.3},
        "time": {"t_end": 0.01, "dt": 1e-3},
        "output": {"every": 1, "fields": [], "vtu": False}})
    return solver_module.FlowSolver(spec, build_scene(spec), 1e-3)


def test_an_implicit_free_surface_flags_its_particles_but_keeps_their_pressure_and_continuity():
    """condition 'implicit' (spec.FreeSurface): the top row is flagged as with 'imposed', but a top particle
    keeps the p of its density (Tait) and its Dρ/Dt; 'imposed' sets p = ρ0 g dx/2 and Dρ/Dt = 0 there."""
    results = {}
    for condition in ("imposed", "implicit"):
        solver = _water_layer(condition)
        top = np.flatnonzero(solver.x[: solver.nf, 1] > 0.5)
        rho, v = solver.rho.copy(), solver.v.copy()
        rho[top[5]] = 1010.0  # compressed above its hydrostatic density
        v[top[6], 1] = -0.1  # approaching the row below: a convergent velocity there
        drho, _ = solver.derivatives(solver.x, v, rho)
        assert solver.surface[top].all()  # (and the open ends of the layer)
        results[condition] = solver.p[top[5]], drho[top[6]], solver.pressure(rho[top[5:6]])[0]
    p_imposed, drho_imposed, _ = results["imposed"]
    p_implicit, drho_implicit, p_eos = results["implicit"]
    assert p_imposed == pytest.approx(1000.0 * 9.81 * 0.05, rel=0.01)  # the layer above it, half of √ΔV = √(m/ρ)
    assert p_implicit == pytest.approx(p_eos, rel=1e-12) and p_eos > 2.0 * p_imposed
    assert drho_imposed == 0.0 and drho_implicit != 0.0


def test_an_implicit_free_surface_does_not_let_a_surface_particle_expand_below_rho0():
    """The one exception to 'implicit': a surface particle below ρ0 (a splash thinning out) is held at ρ0 and
    p = p(ρ0); without it the SPH dam break stopped at t* = 3.4 with a splash particle at ρ = 0.499 ρ0."""
    solver = _water_layer("implicit")
    top = np.flatnonzero(solver.x[: solver.nf, 1] > 0.5)
    solver.rho[top[3]] = 990.0
    solver.v[top[3], 1] = 0.5  # moving away from the row below: it would thin out further
    solver.step()
    rho, _ = solver.predicted()
    assert rho[top[3]] == 1000.0 and solver.p[top[3]] == solver.p_ref
    assert rho[top[4]] > 1000.0  # its neighbours in the row keep their own (hydrostatic) density


def test_the_implicit_free_surface_needs_the_symmetric_pressure_term():
    tree = _water_layer("implicit").spec.model_dump()
    tree["discretisation"].update(method="fpm", sph_pressure="difference")
    with pytest.raises(ValueError, match="condition 'implicit'"):
        CaseSpec.model_validate(tree)


@pytest.mark.parametrize("option", [{"transport_velocity": {}}, {"density": "summation"}])
def test_a_transport_velocity_or_summation_density_beside_walls_that_do_not_fill_the_support_is_refused(
        tmp_path, option):
    # a periodic channel at rest between single wall rows: the background push −(p_b/ρ) Σ g_ij is not zero
    # beside them, and the fluid moved at 1.2 m/s within 0.02 s before this check (found by random option
    # combinations); the summed density reads the same deficit as expansion. The cavity preset's three
    # lattice rows fill the support and pass
    fluid = {"origin": [0.0, 0.0], "size": [0.4, 0.4], "counts": [8, 8]}
    spec = single_particle(
        geometry={"fluid": [fluid], "periodic": [[0.0, 0.4], None],
                  "walls": [{"start": [0.0, 0.0], "end": [0.4, 0.0], "count": 8},
                            {"start": [0.0, 0.4], "end": [0.4, 0.4], "count": 8}]},
        fluid={"rho0": 1000.0, "nu": 1e-3}, body_force=[0.0, 0.0], time={"t_end": 0.02, "dt": "auto"},
        discretisation={"h_over_dx": 1.3, "viscous_blend": 1.0, **option})
    with pytest.raises(ValueError, match=rf"{next(iter(option))}: 32 fluid particles next to a wall .* fill evenly"):
        fpm_core.run(spec, tmp_path)
    assert not (tmp_path / "results.vtkhdf").exists()  # refused before anything is written
    cavity = fpm_core.preset("cavity", re=100.0, resolution=16, frame="lagrangian")
    scene = build_scene(cavity)
    solver_module.FlowSolver(cavity, scene, 1e-5).check_transport_walls_at_start()


def test_the_summation_density_is_the_particles_kernel_sum_and_keeps_their_volume():
    """discretisation.density = "summation" (Adami et al. 2013, ρ_i = m_i Σ_j W_ij): after 40 steps of a sheared,
    compressing periodic flow (particles moved up to 0.3 spacings) each ρ_i is m_i/ΔV_i⁰ times
    naive.number_density at the particles' positions, and their volumes m/ρ fill the box as the lattice's did
    (measured −0.024 %; bound 0.1 %)."""
    from fpm_core import naive

    def solver(density):
        spec = single_particle(
            geometry={"fluid": [{"origin": [0.0, 0.0], "size": [1.2, 1.2], "counts": [12, 12],
                                 "velocity": ["0.5*sin(2*pi*y/1.2) + 0.2*sin(2*pi*x/1.2)", "0.3*cos(2*pi*x/1.2)"]}],
                      "periodic": [[0.0, 1.2], [0.0, 1.2]]},
            fluid={"rho0": 1000.0, "nu": 1e-3}, eos={"kind": "linear", "sound_speed": 20.0}, body_force=[0.0, 0.0],
            discretisation={"h_over_dx": 1.3, "viscous_blend": 1.0, "density": density})
        return solver_module.FlowSolver(spec, build_scene(spec), 1e-3)

    assert "summation_density" not in solver("continuity").plan
    summed = solver("summation")
    start_volume = (summed.mass / summed.rho[: summed.nf]).sum()
    for _ in range(40):
        summed.step()
    rho, _ = summed.predicted()
    nf = summed.nf
    expected = summed.mass / summed.scene.volume[:nf] * naive.number_density(
        summed.x, summed.scene.volume, summed.h, np.zeros(nf, bool), nf, periodic=[(0.0, 1.2), (0.0, 1.2)])
    np.testing.assert_allclose(rho[:nf], expected, rtol=1e-12)
    assert np.abs(summed.x - summed.scene.x).max() > 0.02  # off the lattice
    assert abs((summed.mass / rho[:nf]).sum() / start_volume - 1.0) < 1e-3


@pytest.mark.parametrize("case, steps", [("poiseuille", 50), ("dam_break", 50)])
def test_gradient_weights_in_float32_stay_within_their_error_budget(case, steps):
    """discretisation.gradient_weight_precision = "float32" stores g_ij in float32 (formed in float64): the state
    after 50 steps stays within 1e-7 of the float64 run's (velocity relative to its largest value, positions to
    the distance it allows; measured 7e-10 in the channel and 4e-9 in the dam break at 20 across: float32
    rounds g_ij to 6e-8 relative, and the sums average it), and differs from it (the option is not ignored).
    The validation numbers moved by ≤ 1e-9 in the channels and cavity and 0.0013 H0 in the dam break's front
    (docs/performance.md, compact pair storage)."""
    from fpm_core.presets import preset
    from fpm_core.timestep import resolve_time_step

    states = {}
    for precision in ("float64", "float32"):
        spec = preset(case, resolution=20)
        spec = spec.model_copy(update={"discretisation": spec.discretisation.model_copy(
            update={"gradient_weight_precision": precision})})
        scene = build_scene(spec)
        solver = solver_module.FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
        for _ in range(steps):
            solver.step()
        assert solver.grad_weight.dtype == np.dtype(precision)
        rho, v = solver.predicted()
        states[precision] = (solver.x.copy(), v.copy(), rho.copy())
    (x64, v64, rho64), (x32, v32, rho32) = states["float64"], states["float32"]
    scale = np.abs(v64).max()
    assert 0.0 < np.abs(v32 - v64).max() <= 1e-7 * scale
    assert np.abs(rho32 - rho64).max() <= 1e-7 * rho64.max()
    assert np.abs(x32 - x64).max() <= 1e-7 * scale * steps * solver.dt
