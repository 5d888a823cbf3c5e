"""Still water (preset ``still_water``): a 1 m × 0.5 m tank of water at rest, 40×20 particles, with the
dam break's physics (Tait, free surface at coverage < 0.65, LJ walls, δ-SPH 0.1 with the Fourtakas et
al. (2019) hydrostatic correction, AV α = 0.2 between fluid particles, tensile clamp). It must stay at
rest: the issue's targets at t* = t √(g/H) = 100 are level drift ≤ 0.5 % of H, floor pressure within
1 % of ρ0 g H (0.5 % with the dynamic condition at the surface), max speed ≤ 1e-3 √(gH) and interior
number density within 2 % of its start. The references are analytic (hydrostatics: p_floor = g × the
water's mass per width; ρ0 g H is that less the compression, 0.49 % here at c0 = 10 √(gH)).

Measured (``python -m pytest -m slow tests/validation/test_still_water.py -s``, one core, shared machine):

| run | level drift | floor p / ρ0gH | floor p / weight | max speed / √(gH) | packing |
|---|---|---|---|---|---|
| FPM 40×20, t* = 100 | −0.28 % | 1.0018 | 0.9969 | 2.9e-5 | 0.29 % |
| SPH 40×20, t* = 100 | −4.37 % (target missed) | 1.0032 | 0.9983 | 6.3e-3 (missed) | 0.97 % |
| SPH 40×20, t* = 100, ``free_surface.condition = "implicit"`` | −0.98 % (missed) | 1.0034 | 0.9985 | 1.65e-3 (missed) | 0.20 % |
| SPH 20×10, t* = 20, implicit (default suite) | −0.11 % | 0.9951 | | 3.1e-4 | 0.03 % |
| FPM 20×10, t* = 20 (default suite) | −0.09 % | 1.0032 | | 5.2e-5 | 0.11 % |

FPM now also reverses its pressure self-coupling (``stabilisers.stable_self_coupling``); the 40×20 run to
t* = 100 gave the FPM row above to every printed digit (−0.276 %, 1.0018, 0.9969, 2.94e-5, 0.29 %).

Before (issue 11, plain δ-SPH, p = 0 on the top row): FPM −19 %, SPH −41 %, floor −2.1 %.
"""

import meshio
import numpy as np
import pytest

from fpm_core.presets import preset
from fpm_core.solver import run
from fpm_core.spec import CaseSpec, FluidPolygon, FreeSurface, MeshFluid, WallPolyline
from fpm_core.validation import still_water_case


def _report(method, m):
    print(f"\n{method}: t* {m.t_star:.0f}, level drift {100 * m.level_drift:+.3f} % H, floor p / ρ0gH "
          f"{m.floor_pressure:.4f}, / weight {m.weight_pressure:.4f}, max speed {m.max_speed:.2e} √(gH), "
          f"packing {100 * m.packing:.2f} %")


def _assert_targets_met(m, floor):
    """The issue's still-water targets: level within 0.5 % of H, floor pressure within ``floor`` of ρ0 g H,
    max speed ≤ 1e-3 √(gH), interior number density within 2 % of its start."""
    assert abs(m.level_drift) <= 0.005
    assert abs(m.floor_pressure - 1.0) <= floor
    assert m.max_speed <= 1e-3
    assert m.packing <= 0.02


def test_still_water_fpm_coarse_holds_to_t_star_20(tmp_path):
    # the representative default-suite run: 20×10 particles to t* = 20
    _, m = still_water_case("fpm", tmp_path, t_star_end=20.0, resolution=10)
    _report("fpm", m)
    _assert_targets_met(m, floor=0.01)


@pytest.mark.slow
def test_still_water_fpm_40x20_to_t_star_100(tmp_path):
    _, m = still_water_case("fpm", tmp_path, t_star_end=100.0)
    _report("fpm", m)
    _assert_targets_met(m, floor=0.005)
    assert abs(m.weight_pressure - 1.0) <= 0.005


@pytest.mark.slow
def test_still_water_sph_40x20_to_t_star_100(tmp_path):
    _, m = still_water_case("sph", tmp_path, t_star_end=100.0)
    _report("sph", m)
    # targets met: floor pressure, packing; missed: the level sinks 4.4 % and the speed is 6.3e-3 √(gH) at
    # t* = 100 (measured; the plain δ-SPH term gave 41 %): asserted as measured so a change shows
    assert abs(m.floor_pressure - 1.0) <= 0.005
    assert -0.06 <= m.level_drift <= -0.02
    assert m.max_speed <= 1e-2
    assert m.packing <= 0.02  # met


def test_still_water_fpm_coarse_with_the_antuono_correction_holds_to_t_star_20(tmp_path):
    """δ-SPH with Antuono et al.'s (2010) correction (the renormalised ∇ρ's linear part removed), 20×10 to
    t* = 20, against the issue's still-water targets. Its ∇ρ takes the walls' ρ from their extrapolated
    pressure; with the walls at ρ0 (before) the floor rows saw a jump of ρ − ρ0 and the water sank: level
    −14.7 % H, packing +52 %, 0.08 √(gH) here. Measured now: level +0.01 %, floor p 1.0030 ρ0gH, 3.1e-4 √(gH),
    packing 0.003 %."""
    base = preset("still_water", resolution=10).stabilisers
    antuono = base.model_copy(update={"delta_sph": base.delta_sph.model_copy(update={"correction": "antuono"})})
    _, m = still_water_case("fpm", tmp_path, t_star_end=20.0, resolution=10, stabilisers=antuono)
    _report("fpm antuono", m)
    _assert_targets_met(m, floor=0.01)


def test_still_water_sph_coarse_with_the_implicit_surface_holds_to_t_star_20(tmp_path):
    """SPH with ``free_surface.condition = "implicit"`` (the symmetric ∇p's own surface condition, Colagrossi
    et al. 2009), 20×10 to t* = 20, against the issue's still-water targets. Measured: level −0.11 % H, speed
    3.1e-4 √(gH), floor p 0.9951 ρ0gH, packing 0.03 %; the preset's imposed condition misses the level and the
    speed here (−0.61 %, 1.8e-3)."""
    _, m = still_water_case("sph", tmp_path, t_star_end=20.0, resolution=10,
                            free_surface=FreeSurface(threshold=0.65, condition="implicit"))
    _report("sph implicit", m)
    _assert_targets_met(m, floor=0.01)


@pytest.mark.slow
def test_still_water_sph_40x20_with_the_implicit_surface_to_t_star_100(tmp_path):
    _, m = still_water_case("sph", tmp_path, t_star_end=100.0,
                            free_surface=FreeSurface(threshold=0.65, condition="implicit"))
    _report("sph implicit", m)
    # measured −0.98 % (missed; imposed −4.37 %): four top particles drop 1.2-1.4 dx into the row below at
    # t* ≈ 55, the rest of the top row 0.12 dx; speed 1.65e-3 √(gH) (missed; imposed 6.3e-3), asserted as measured
    assert abs(m.floor_pressure - 1.0) <= 0.005
    assert -0.015 <= m.level_drift <= -0.005
    assert m.max_speed <= 3e-3
    assert m.packing <= 0.02  # met


def _rotated_still_water(theta_deg: float, out_dir, t_star_end: float):
    """The still_water preset (20×10) turned by theta as a whole: the water as a quad mesh of the
    rotated lattice (MeshFluid, hydrostatic), the wall segments and the gravity turned with it."""
    theta = np.radians(theta_deg)
    turn = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    base = preset("still_water", resolution=10)
    block = base.geometry.fluid[0]
    (nx, ny), dx = block.counts, block.spacing
    nodes = np.stack(np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), indexing="ij"), -1).reshape(-1, 2) * dx
    node = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    quads = np.stack([node[:-1, :-1], node[1:, :-1], node[1:, 1:], node[:-1, 1:]], -1).reshape(-1, 4)
    mesh = out_dir / "water.vtu"
    meshio.write(mesh, meshio.Mesh(np.column_stack([nodes @ turn.T, np.zeros(len(nodes))]), [("quad", quads)]))
    walls = [w.model_copy(update={"start": tuple(turn @ w.start), "end": tuple(turn @ w.end)})
             for w in base.geometry.walls]
    spec = base.model_copy(update={
        "geometry": base.geometry.model_copy(update={"fluid": [MeshFluid(path=str(mesh), hydrostatic=True)],
                                                     "walls": walls}),
        "body_force": tuple(turn @ base.body_force),
        "time": base.time.model_copy(update={"t_end": t_star_end * base.output.measures[-1].scale})})
    result = run(CaseSpec.model_validate(spec.model_dump()), out_dir / "run")
    nf = result.metadata["fluid_particles"]
    return result, result.frame(result.n_frames - 1)["position"][:nf] @ turn, dx  # positions turned back


def test_still_water_is_the_same_in_a_tilted_frame(tmp_path):
    """Rotation invariance: the whole tank turned by 30° (gravity with it) must do what the upright tank
    does. The FPM operator, the wall terms and the free surface are invariant, so the reference is the
    upright run itself (to round-off); before hydrostatic depths were taken along the body force (they
    were taken along y), the turned tank started out of balance: 0.08 √(gH) at once, 0.11 dx off at t* = 20."""
    (tmp_path / "up").mkdir()
    (tmp_path / "turned").mkdir()
    upright, x_upright, dx = _rotated_still_water(0.0, tmp_path / "up", t_star_end=5.0)
    turned, x_turned, _ = _rotated_still_water(30.0, tmp_path / "turned", t_star_end=5.0)
    speed_scale = np.sqrt(9.81 * 0.5)
    assert turned.diagnostics["max_speed"].max() / speed_scale <= 2.0 * upright.diagnostics["max_speed"].max() / \
        speed_scale + 1e-6
    assert np.abs(x_turned - x_upright).max() <= 1e-6 * dx


def _sloping_bed(t_star_end: float, wall_force="preset") -> CaseSpec:
    """Still water over a bed sloping 1:4, built from the spec by hand: the water a polygon (hydrostatic),
    three rows of polyline walls half a spacing apart outward from its edges, the preset's physics."""
    base = preset("still_water")
    dx, length, depth, slope = 0.025, 1.0, 0.5, 0.25
    fluid = FluidPolygon(vertices=[(0, 0), (length, slope * length), (length, depth), (0, depth)], spacing=dx,
                         hydrostatic=True)
    normal = np.array([slope, -1.0]) / np.hypot(slope, 1.0)  # out of the bed
    walls = []
    for row in range(3):
        out = (row + 0.5) * dx
        left, right = -out, length + out
        bed = lambda x: slope * x + out * (normal[1] - slope * normal[0])  # the bed line moved out by ``out``
        walls.append(WallPolyline(points=[(left, 1.5 * depth), (left, bed(left)), (right, bed(right)),
                                          (right, 1.5 * depth)], spacing=dx))
    update = {"geometry": base.geometry.model_copy(update={"fluid": [fluid], "walls": walls}),
              "time": base.time.model_copy(update={"t_end": t_star_end * base.output.measures[-1].scale})}
    if wall_force != "preset":
        update["wall_force"] = wall_force
    return CaseSpec.model_validate(base.model_copy(update=update).model_dump())


def test_a_wall_force_that_would_throw_particles_off_is_refused():
    """The lattice cut by the sloping bed leaves particles 0.62 dx from a wall particle, inside the preset's
    cutoff r0 = dx: the force there (4.7e5 m/s²) would move it 4.6 spacings in the first step, and the run blew
    up at step 2 before."""
    with pytest.raises(ValueError, match="wall_force.cutoff"):
        run(_sloping_bed(1.0), "unused")


def test_still_water_over_a_sloping_bed_holds(tmp_path):
    """Without the wall force (the wall pressure holds the water) the tank stays at rest: the issue's still-water
    targets, speed ≤ 1e-3 √(gH) and level drift ≤ 0.5 % of H, at t* = 10. Measured: 3.6e-5 √(gH), +0.13 %
    at t* = 20 (the same with the cutoff lowered to 0.6 dx, where the force never acts)."""
    result = run(_sloping_bed(10.0, wall_force=None), tmp_path)
    nf = result.metadata["fluid_particles"]
    first, last = result.frame(0)["position"][:nf], result.frame(result.n_frames - 1)["position"][:nf]
    top = first[:, 1] > 0.5 - 0.025  # the top row of particles, followed
    drift = (last[top, 1].mean() - first[top, 1].mean()) / 0.5
    speed = result.diagnostics["max_speed"][-1] / np.sqrt(9.81 * 0.5)
    print(f"\nsloping bed, t* = 10: max speed {speed:.2e} √(gH), level drift {100 * drift:+.3f} % H")
    assert speed <= 1e-3
    assert abs(drift) <= 0.005


def _first_accelerations(method, **discretisation):
    """Dv_y/Dt / g at t = 0 of the still_water preset (``discretisation`` changed), averaged per lattice row
    (middle of the tank), top row first."""
    import fpm_core
    from fpm_core.scene import build_scene
    from fpm_core.solver import FlowSolver
    from fpm_core.timestep import resolve_time_step

    spec = fpm_core.preset("still_water", method=method)
    spec = spec.model_copy(update={"discretisation": spec.discretisation.model_copy(update=discretisation)})
    scene = build_scene(spec)
    solver = FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
    _, dv = solver.derivatives(solver.x, solver.v, solver.rho)
    x = solver.x[: solver.nf]
    dx = spec.geometry.fluid[0].spacing
    row = np.round(x[:, 1] / dx - 0.5).astype(int)
    middle = (x[:, 0] > 0.2) & (x[:, 0] < 0.8)
    return np.array([dv[middle & (row == r), 1].mean() for r in range(row.max(), -1, -1)]) / 9.81


def test_why_sph_still_water_sinks_its_start_is_not_at_rest_under_the_symmetric_pressure_term():
    # the hydrostatic start is exact for a consistent ∇p (FPM: |Dv/Dt| < 1e-3 g in every row); Monaghan's
    # symmetric term is not consistent where the support is cut: measured −4.5 % g on the top row, +6.5 % g on
    # the second, +1.05 % g below (ρ varies with depth). The top two rows close up, the surface particles
    # settle into the second row (layer spacing 0.61 dx at t* = 63, the bulk's within 2 %), the level falls
    # although the water's volume Σ m/ρ holds to 1e-4: the SPH miss in the table above
    sph, fpm = _first_accelerations("sph"), _first_accelerations("fpm")
    assert abs(fpm).max() < 1e-3
    assert sph[0] == pytest.approx(-0.0445, abs=0.003) and sph[1] == pytest.approx(0.0653, abs=0.003)
    assert abs(sph[5:-3] - 0.0105).max() < 0.002


@pytest.mark.parametrize("discretisation, rows", [
    ({"kernel": "wendland_c2"}, (-0.0610, 0.0085, -0.0261)),
    ({"h_over_dx": 1.1}, (-0.0120, 0.0051, -0.0033)),
    ({"h_over_dx": 1.5}, (-0.0872, 0.1002, 0.0067))])
def test_the_sph_start_imbalance_is_set_by_the_kernel_and_its_support(discretisation, rows):
    # the top two rows' terms grow with the support cut by the surface (2h reaches two rows up at h = 1.3 dx),
    # the bulk's is the lattice sum of the kernel gradient (its sign even flips with Wendland C2): the
    # measured values of docs/validation.md (still water, session 3); the preset (cubic, 1.3 dx) in the test above
    sph = _first_accelerations("sph", **discretisation)
    assert sph[0] == pytest.approx(rows[0], abs=0.002) and sph[1] == pytest.approx(rows[1], abs=0.002)
    assert abs(sph[5:-3] - rows[2]).max() < 0.001
