"""Equations of Sections 3–4 (Eqs. 19–21, 25–28) and the time-step rules, one by one."""

import math

import numpy as np
import pytest

from fpm_core import naive, physics
from fpm_core.kernels import SUPPORT
from fpm_core.neighbours import _build
from fpm_core.timestep import resolve_time_step, sound_speed, stable_coefficients, time_step_limits
from fpm_core.presets import poiseuille
from fpm_core.spec import SoundSpeedEstimate

from .pair_weights import solver_weights


def test_linear_eos_eq26():
    rho = np.array([990.0, 1000.0, 1010.0])
    np.testing.assert_allclose(physics.pressure_linear(rho, 2.0), 4.0 * rho)


def test_tait_eos_eq25():
    rho = np.array([1000.0, 1010.0])
    c, gamma = 50.0, 7.0
    b = 1000.0 * c**2 / gamma
    np.testing.assert_allclose(physics.pressure_tait(rho, 1000.0, c, gamma), [0.0, b * (1.01**7 - 1)])


def test_sound_speed_eq28_takes_the_largest_term():
    # V²/δ = 1e-4, νV/(δL) = 1e-6·1e-3/(0.01·1e-3) = 1e-4·1, FL/δ = 8e-4·1e-3/0.01 = 8e-5
    assert physics.sound_speed_estimate(0.01, 1e-3, 1e-3, 1e-6, 8e-4) == pytest.approx(math.sqrt(1e-4))
    assert physics.sound_speed_estimate(0.01, 1e-3, 1e-5, 1e-6, 0.0) == pytest.approx(math.sqrt(1e-2))


def test_strain_rate_eq19():
    grad_v = np.zeros((1, 2, 2))
    grad_v[0] = [[1.0, 2.0], [3.0, -4.0]]  # [β, α] = ∂v^β/∂x^α
    out = np.empty((1, 3))
    physics.strain_rate(grad_v, out)
    div = 1.0 - 4.0
    np.testing.assert_allclose(out[0], [2 * 1.0 - 2 / 3 * div, 2.0 + 3.0, 2 * -4.0 - 2 / 3 * div])


def test_continuity_and_momentum_eq20():
    rho = np.array([1000.0, 1000.0])
    grad_v = np.array([[[0.1, 0.0], [0.0, 0.2]], [[0.0, 0.0], [0.0, 0.0]]])
    drho = np.zeros(1)
    physics.continuity(rho, grad_v, 1, drho)  # only the first (fluid) particle
    assert drho[0] == pytest.approx(-1000.0 * 0.3)
    grad_p = np.array([[10.0, -20.0], [0.0, 0.0]])
    grad_eps = np.zeros((2, 3, 2))
    grad_eps[0, 0, 0] = 1.0  # ∂ε^xx/∂x
    grad_eps[0, 1, 1] = 2.0  # ∂ε^xy/∂y
    grad_eps[0, 1, 0] = 3.0  # ∂ε^xy/∂x
    grad_eps[0, 2, 1] = 4.0  # ∂ε^yy/∂y
    dv = np.zeros((1, 2))
    mu = 1e-3
    physics.momentum(rho, grad_p, grad_eps, mu, np.array([0.5, -9.81]), 1, dv)
    np.testing.assert_allclose(dv[0], [-10.0 / 1000 + mu / 1000 * 3.0 + 0.5, 20.0 / 1000 + mu / 1000 * 7.0 - 9.81])


def test_repulsive_force_only_inside_cutoff_and_along_centreline():
    # the pair factor f of Section 5.1's force f (x_i − x_j); r0 = D = 1
    q = 1.0 / 0.9
    assert physics._repulsive_pair(0.81, 1.0, 1.0, 12, 4) == pytest.approx((q**12 - q**4) / 0.81)
    assert physics._repulsive_pair(1.21, 1.0, 1.0, 12, 4) == 0.0  # r = 1.1 > r0
    # the dense reference: along the line of centres, from wall particles only
    x = np.array([[0.0, 0.9], [0.0, 2.0], [0.0, 0.0]])  # fluid, fluid, wall
    out = naive.repulsive_force(x, 2, 1.0, 1.0, 12, 4)
    assert out[0, 0] == 0.0 and out[0, 1] == pytest.approx((q**12 - q**4) * 0.9 / 0.81)
    assert np.all(out[1] == 0.0)


def test_repulsive_force_kernel_matches_the_dense_reference():
    rng = np.random.default_rng(3)
    nf = 60
    x = np.vstack([rng.random((nf, 2)), np.column_stack([np.linspace(0, 1, 30), np.full(30, -0.02)])])
    cutoff = 0.08
    start, index = _build(x, np.full(len(x), cutoff), np.zeros(2), np.zeros(2), nf)
    out = np.empty((nf, 2))
    physics.repulsive_force(x, np.zeros(2), start, index, nf, 2.0, cutoff, 12, 4, out)
    ref = naive.repulsive_force(x, nf, 2.0, cutoff, 12, 4)
    assert np.abs(ref).max() > 0.0  # some fluid particles are inside the cutoff
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_time_step_limits_and_refusal():
    spec = poiseuille(resolution=40)
    h = 1.1 * 1e-3 / 40
    limits = time_step_limits(spec, h)
    assert limits.viscous == pytest.approx(0.125 * h * h / 1e-6)
    assert limits.acoustic == pytest.approx(0.25 * h / 2.5e-4)
    assert limits.body_force == pytest.approx(0.25 * math.sqrt(h / 2e-4))
    assert resolve_time_step(spec, h) == 1e-4  # the paper's dt is inside the measured limit
    too_big = spec.model_copy(update={"time": spec.time.model_copy(update={"dt": 1e-2})})
    with pytest.raises(ValueError, match="viscous stability limit"):
        resolve_time_step(too_big, h)
    auto = spec.model_copy(update={"time": spec.time.model_copy(update={"dt": "auto"})})
    assert resolve_time_step(auto, h) == pytest.approx(limits.smallest[1])


def test_direct_laplacian_tightens_the_viscous_refusal_limit():
    # measured on Poiseuille at 20 across: nested stable to 0.7 h²/ν, direct (blend 1) to 0.2
    h = 1.1 * 1e-3 / 40
    specs = [poiseuille(resolution=40, viscous_blend=b) for b in (0.0, 1.0, 0.5)]
    nested, direct, half = (time_step_limits(spec, h, stable_coefficients(spec)).viscous for spec in specs)
    assert nested == pytest.approx(0.4 * h * h / 1e-6) and direct == pytest.approx(0.2 * h * h / 1e-6)
    assert direct < half < nested
    assert resolve_time_step(poiseuille(resolution=40, viscous_blend=1.0), h) == 1e-4  # the paper's dt still runs


def test_sound_speed_from_density_variation():
    spec = poiseuille()
    est = spec.model_copy(update={"eos": spec.eos.model_copy(update={"sound_speed": SoundSpeedEstimate(
        density_variation=0.01, velocity_scale=2.5e-5, length_scale=1e-3)})})
    assert sound_speed(est) == pytest.approx(math.sqrt(max(2.5e-5**2, 1e-6 * 2.5e-5 / 1e-3, 2e-4 * 1e-3) / 0.01))


def test_tensile_clamp_removes_tension_only():
    p = np.array([-5.0, 0.0, 7.0, -3.0])
    physics.tensile_clamp(p, 0.0, 3)  # the fourth (a wall particle) is left alone
    np.testing.assert_array_equal(p, [0.0, 0.0, 7.0, -3.0])


def _lattice(n, dx):
    g = (np.arange(n) + 0.5) * dx
    return np.array([(a, b) for a in g for b in g])


def test_particle_shift_is_zero_on_a_lattice_and_restores_a_displaced_particle():
    from fpm_core.neighbours import find_neighbours

    dx, n = 1.0, 9
    x = _lattice(n, dx)
    centre = n * n // 2
    h = np.full(len(x), 1.1 * dx)
    v = np.ones_like(x)  # |v| = √2: the shift scales with A h |v| dt
    movable = np.zeros(len(x), dtype=bool)
    movable[centre] = True
    out = np.empty_like(x)
    for offset, sign in ((0.0, 0.0), (0.2, -1.0)):
        y = x.copy()
        y[centre, 0] += offset
        nb = find_neighbours(y, 2.0 * h)
        physics.particle_shift(y, v, np.zeros(2), nb.start, nb.index, np.full(len(x), dx * dx), h, 0, dx, 2.0,
                               0.01, movable, np.zeros(len(x), dtype=bool), len(x), out)
        assert np.all(out[~movable] == 0.0)
        if sign == 0.0:
            assert np.abs(out[centre]).max() < 1e-15  # symmetric support: no shift
        else:
            assert out[centre, 0] < 0.0 and abs(out[centre, 1]) < 1e-15  # pushed back towards its site


def test_sph_symmetric_pressure_gradient_monaghan_1994():
    # two particles at equal pressure repel along the line of centres, equal and opposite (momentum conserved)
    x = np.array([[0.0, 0.0], [0.8, 0.0]])
    start = np.array([0, 1, 2])
    index = np.array([1, 0], dtype=np.int32)
    p = np.array([5.0, 5.0])
    rho = np.array([1000.0, 1000.0])
    vol = np.array([1.0, 1.0])
    out = np.zeros((2, 2))
    physics.sph_symmetric_pressure_gradient(x, np.zeros(2), start, start[1:], index, p, rho, vol, np.ones(2), 0, 2, out)
    dw = 15.0 / (7.0 * math.pi) * (-2.0 * 0.8 + 1.5 * 0.64)  # cubic spline W'(r = 0.8), h = 1 (2D)
    grad_w = -dw  # ∇_0 W_01 = W' (x_0 − x_1)/r, along +x
    expected = 1000.0 * (1000.0 * 1.0) * (2.0 * 5.0 / 1000.0**2) * grad_w
    assert out[0, 0] == pytest.approx(expected) and out[1, 0] == pytest.approx(-expected)
    assert expected > 0 and np.all(out[:, 1] == 0.0)  # −∇p_0/ρ points away from particle 1: repulsion


def test_free_surface_scan_clears_a_void_and_keeps_the_outer_ring():
    # Marrone et al. (2010): coverage alone flags the rim of a one- or two-particle interior void
    # (measured 4 and 6 particles below 0.75); the umbrella scan clears them and keeps the outer ring
    from fpm_core.neighbours import find_neighbours

    dx, n = 1.0, 14
    lattice = _lattice(n, dx)
    for width, flagged in ((0.1, 4), (0.6, 6)):
        hole = (np.abs(lattice[:, 0] - 6.5 - (width > 0.5) * 0.5) < width) & (np.abs(lattice[:, 1] - 6.5) < 0.1)
        x = lattice[~hole]
        count = len(x)
        vol, h = np.full(count, dx * dx), np.full(count, 1.1 * dx)
        nb = find_neighbours(x, 2.0 * h)
        cov = solver_weights(x, vol, h, np.zeros(2), nb.start, nb.index, weight_from=count).coverage
        surface = cov < 0.75
        ring = np.isclose(x, 0.5).any(axis=1) | np.isclose(x, n - 0.5).any(axis=1)
        assert (surface & ~ring).sum() == flagged and np.all(surface[ring])
        physics.free_surface_scan(x, np.zeros(2), nb.start, nb.index, vol, h, 0, cov < 0.2, count, surface)
        np.testing.assert_array_equal(surface, ring)


@pytest.mark.parametrize("tait, gamma", [(True, 7.0), (True, 1.0), (False, 1.0)])
def test_hydrostatic_pressure_solves_dp_dd_equals_rho_g(tait, gamma):
    rho0, c, g = 1000.0, 20.0, 9.81
    depth = np.linspace(0.0, 2.0, 2001)
    p = physics.hydrostatic_pressure(depth, g, rho0, c, gamma, tait)
    b = rho0 * c * c / gamma
    rho = rho0 * (1.0 + p / b) ** (1.0 / gamma) if tait else rho0 + p / (c * c)  # the inverse EOS
    np.testing.assert_allclose(np.gradient(p, depth)[1:-1], (rho * g)[1:-1], rtol=1e-6)
    assert p[0] == 0.0 and p[-1] > rho0 * g * 2.0  # heavier than ρ0 g d: the fluid is compressed


def test_number_density_matches_the_dense_reference_and_skips_the_surface():
    rng = np.random.default_rng(4)
    n, nf = 70, 60
    x = rng.random((n, 2))
    vol0, h = rng.uniform(0.5, 1.5, n) / n, np.full(n, 1.4 / np.sqrt(n))
    surface = rng.random(nf) < 0.1
    start, index = _build(x, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), nf)
    out = np.empty(nf)
    physics.number_density(x, np.zeros(2), start, index, vol0, h, 0, surface, nf, out)
    ref = naive.number_density(x, vol0, h, surface, nf)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(ref))
    assert np.isfinite(out).sum() > 5
    np.testing.assert_allclose(out[np.isfinite(out)], ref[np.isfinite(ref)], rtol=1e-12)


def test_tangential_particle_shift_moves_a_surface_particle_along_the_surface_only():
    """Lind et al. (2012): at the free surface δr keeps only its part normal to n = Σ_j ∇W ΔV_j. The top-row
    particle of a lattice block, displaced along the row and up: its shift is along the row, none out of it."""
    from fpm_core.neighbours import find_neighbours

    dx, n = 1.0, 9
    x = _lattice(n, dx)
    top = int(np.flatnonzero((x[:, 1] == x[:, 1].max()) & (x[:, 0] == x[n // 2 * n, 0]))[0])
    x[top] += (0.2, 0.2)
    h, v = np.full(len(x), 1.1 * dx), np.ones_like(x)
    movable = np.zeros(len(x), dtype=bool)
    movable[top] = True
    nb = find_neighbours(x, 2.0 * h)
    free, along = np.empty_like(x), np.empty_like(x)
    for tangential, out in ((np.zeros(len(x), dtype=bool), free), (movable, along)):
        physics.particle_shift(x, v, np.zeros(2), nb.start, nb.index, np.full(len(x), dx * dx), h, 0, dx, 2.0,
                               0.01, movable, tangential, len(x), out)
    normal = np.zeros(2)
    for j in nb.index[nb.start[top]:nb.start[top + 1]]:
        r = np.hypot(*(x[top] - x[j]))
        normal += naive.kernel_derivative(np.array([r]), 1.1 * dx, 2)[0] / r * (x[top] - x[j])
    assert abs(free[top] @ normal) > 0.1 * np.hypot(*free[top]) * np.hypot(*normal)  # the plain shift leaves the row
    assert abs(along[top] @ normal) < 1e-12 * np.hypot(*free[top]) * np.hypot(*normal)
    assert along[top, 0] < 0.0  # still pushed back along the row


def test_kernel_continuity_matches_the_dense_reference():
    rng = np.random.default_rng(5)
    n, nf = 70, 60
    x, v = rng.random((n, 2)), rng.normal(size=(n, 2))
    rho, vol, h = rng.uniform(990.0, 1010.0, n), rng.uniform(0.5, 1.5, n) / n, np.full(n, 1.4 / np.sqrt(n))
    start, index = _build(x, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), nf)
    out = np.empty(nf)
    physics.kernel_continuity(x, np.zeros(2), start, start[1:], index, v, rho, vol, h, 0, nf, out)
    np.testing.assert_allclose(out, naive.kernel_continuity(x, v, rho, vol, h, nf), rtol=1e-10, atol=1e-12)


def test_kernel_continuity_is_the_rate_of_the_number_density():
    """The kernel form is ρ_i d/dt Σ_j W_ij ΔV_j at fixed volumes (so ρ follows how particles pack): checked
    against a central difference of naive.number_density under a random displacement field."""
    rng = np.random.default_rng(6)
    nx, dx = 9, 0.1
    g = (np.arange(nx) + 0.5) * dx
    x = np.column_stack([a.ravel() for a in np.meshgrid(g, g, indexing="ij")]) + rng.uniform(-0.2, 0.2, (nx * nx, 2)) * dx
    n = len(x)
    v, rho, vol, h = rng.normal(size=(n, 2)), np.full(n, 1000.0), np.full(n, dx * dx), np.full(n, 1.3 * dx)
    start, index = _build(x, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), n)
    out = np.empty(n)
    physics.kernel_continuity(x, np.zeros(2), start, start[1:], index, v, rho, vol, h, 0, n, out)
    eps = 1e-6 * dx
    none = np.zeros(n, dtype=bool)
    rate = (naive.number_density(x + eps * v, vol, h, none, n) - naive.number_density(x - eps * v, vol, h, none, n)) / (2 * eps)
    np.testing.assert_allclose(out, rho * rate, rtol=1e-5, atol=1e-6 * np.abs(out).max())


def test_kernel_continuity_is_minus_rho_div_v_inside_a_lattice():
    # a uniform expansion v = s x: inside a full lattice support the kernel form gives −ρ ∇·v = −2ρs to the lattice
    # sum's accuracy: Σ_j x_ji ⊗ ∇W ΔV_j is 1.054 I for the cubic spline at h = 1.3 dx (the same lattice sum that
    # makes SPH's bulk imbalance of 1.05 % g in still water, docs/validation.md), hence 1.5 %
    nx, dx, s = 15, 0.1, 0.3
    g = (np.arange(nx) + 0.5) * dx
    x = np.column_stack([a.ravel() for a in np.meshgrid(g, g, indexing="ij")])
    n = len(x)
    v, rho, vol, h = s * x, np.full(n, 1000.0), np.full(n, dx * dx), np.full(n, 1.3 * dx)
    start, index = _build(x, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), n)
    out = np.empty(n)
    physics.kernel_continuity(x, np.zeros(2), start, start[1:], index, v, rho, vol, h, 0, n, out)
    inside = np.all(np.abs(x - g.mean()) < 4 * dx, axis=1)
    np.testing.assert_allclose(out[inside], -2.0 * 1000.0 * s, rtol=0.015)


def test_surface_pressure_is_the_hydrostatic_pressure_of_half_a_spacing():
    # a lattice block: the top row faces up (p = ρ0 g dx/2), the bottom row faces down (p = p_ref)
    dx, nx, ny, g = 0.1, 10, 6, 9.81
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * dx, (np.arange(ny) + 0.5) * dx, indexing="ij")
    x = np.column_stack([gx.ravel(), gy.ravel()])
    n = len(x)
    h, vol = np.full(n, 1.3 * dx), np.full(n, dx * dx)
    surface = (x[:, 1] > (ny - 1) * dx) | (x[:, 1] < dx)
    start, index = _build(x, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), n)
    p = np.full(n, -1.0)
    physics.surface_pressure(x, np.zeros(2), start, index, vol, h, 0, surface, np.array([0.0, -g]), 1000.0, 5.0,
                             n, p)
    top = surface & (x[:, 1] > dx) & (x[:, 0] > 2 * dx) & (x[:, 0] < (nx - 2) * dx)  # away from the corners
    np.testing.assert_allclose(p[top], 5.0 + 1000.0 * g * 0.5 * dx, rtol=1e-12)
    np.testing.assert_array_equal(p[surface & (x[:, 1] < dx)], 5.0)
    assert np.all(p[~surface] == -1.0)


def _fpm_pairs(x, vol, h, rows):
    """The solver's FPM pair weights for x: (start, end, active, pair_weight, grad_weight)."""
    n = len(x)
    start, index = _build(x, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), n)
    p = solver_weights(x, vol, h, np.zeros(2), start, index, weight_from=n, operator_rows=rows, pair_weight=True)
    return p.active_start, p.end, p.active, p.pair_weight, p.grad_weight


def _reversed_self_coupling(x, pairs, p, grad_p, rho, surface, dv):
    """Add to dv the reversed self-coupling of every particle of x (all fluid), by the solver's pair pass with it
    as its only term (passes._pair_pass; the factor is physics._self_coupling_factor)."""
    from fpm_core.passes import NO_CORRECTION, _pair_pass

    start, end, active, pair_weight, grad_weight = pairs
    n = len(x)
    _pair_pass(x, np.zeros((n, 2)), np.zeros(2), start, end, active, np.empty(0), p, rho, np.ones(n), np.ones(n), 1.0,
               np.zeros(2), n, False, 0.0, NO_CORRECTION, 1.0, 1.0, np.zeros(2), np.empty((0, 2)), 0.0, 0.0, 0.0, 0.0,
               0, 0, surface, True, grad_weight, pair_weight, grad_p, np.zeros(n), dv)


def test_pressure_self_coupling_matches_the_dense_reference():
    rng = np.random.default_rng(7)
    dx = 1.0
    x = _lattice(7, dx) + rng.uniform(-0.2, 0.2, (49, 2))
    x = x[np.hypot(x[:, 0] - 4.0, x[:, 1] - 3.5) > 1.0]  # a void: lopsided supports around it
    n = nf = len(x)
    vol, h = rng.uniform(0.8, 1.2, n), np.full(n, 1.3 * dx)
    p, rho = rng.uniform(0.0, 5.0, n), rng.uniform(990.0, 1010.0, n)
    grad_p = rng.normal(size=(n, 2))
    surface = rng.random(nf) < 0.2
    dv = np.zeros((nf, 2))
    _reversed_self_coupling(x, _fpm_pairs(x, vol, h, n), p, grad_p, rho, surface, dv)
    ref = naive.pressure_self_coupling(x, p, grad_p, rho, vol, h, surface, nf)
    assert np.abs(ref).max() > 1e-3 and np.all(dv[surface] == 0.0)
    np.testing.assert_allclose(dv, ref, rtol=1e-9, atol=1e-12)


def test_pressure_self_coupling_leaves_a_linear_pressure_field_alone():
    # p̂_i = p_i for p linear in x (FPM's ∇p exact): a hydrostatic field feels nothing, lopsided supports too
    rng = np.random.default_rng(8)
    x = _lattice(8, 1.0) + rng.uniform(-0.25, 0.25, (64, 2))
    n = len(x)
    vol, h = np.ones(n), np.full(n, 1.3)
    p = 1000.0 * 9.81 * (8.0 - x[:, 1]) + 30.0 * x[:, 0]
    grad_p = np.tile([30.0, -9810.0], (n, 1))
    dv = np.zeros((n, 2))
    _reversed_self_coupling(x, _fpm_pairs(x, vol, h, n), p, grad_p, np.full(n, 1000.0), np.zeros(n, bool), dv)
    assert np.abs(dv).max() < 1e-9 * 9.81


def test_fpm_self_mode_grows_at_rate_c_g_and_the_reversed_coupling_makes_it_oscillate():
    # one particle beside a void, its own pressure and velocity perturbed, neighbours frozen (linearised
    # Eqs. 20a/20b with the difference-form FPM gradient): δρ̈ = ±c²|G|²δρ, G = Σ_j g_ij
    x = _lattice(9, 1.0)
    x = x[~((x[:, 1] > 4.6) & (x[:, 1] < 6.4) & (x[:, 0] > 2.6) & (x[:, 0] < 6.4))]  # a void above particle 4.5, 4.5
    n = len(x)
    i = int(np.argmin(np.hypot(x[:, 0] - 4.5, x[:, 1] - 4.5)))
    vol, h = np.ones(n), np.full(n, 1.3)
    pairs = _fpm_pairs(x, vol, h, n)
    start, end, active, _, grad_weight = pairs
    g = grad_weight[start[i]:end[i]].sum(axis=0)
    assert np.hypot(*g) * 1.3 > 0.3  # lopsided
    c, rho0 = 10.0, 1.0
    for reversed_coupling, grows in ((False, True), (True, False)):
        rho, v = np.full(n, rho0), np.zeros((n, 2))
        rho[i] += 1e-12  # stays linear: e^10 · 1e-12 ≪ ρ0
        dt = 0.05 / (c * np.hypot(*g))
        for _ in range(200):
            p = c * c * (rho - rho0)
            grad_p = np.zeros((n, 2))
            grad_p[i] = ((p[active[start[i]:end[i]]] - p[i])[:, None] * grad_weight[start[i]:end[i]]).sum(axis=0)
            dv = np.zeros((n, 2))
            dv[i] = -grad_p[i] / rho[i]
            if reversed_coupling:
                _reversed_self_coupling(x, pairs, p, grad_p, rho, np.zeros(n, bool), dv)
            v[i] += dt * dv[i]
            div = ((v[active[start[i]:end[i]]] - v[i]) * grad_weight[start[i]:end[i]]).sum()
            rho[i] += dt * (-rho[i] * div)
        growth = abs(rho[i] - rho0) / 1e-12
        if grows:  # 200 steps of 0.05/(c|G|): cosh(10) if the rate is c|G|
            assert growth == pytest.approx(math.cosh(10.0), rel=0.1)
        else:
            assert growth < 1.01


def test_transport_velocity_matches_the_dense_reference():
    """Adami et al. (2013) Eqs. 8 and 13 with the FPM weights against naive.transport_velocity (dense solves)."""
    rng = np.random.default_rng(12)
    x = _lattice(7, 1.0) + rng.uniform(-0.2, 0.2, (49, 2))
    n, nf = len(x), 40  # the last 9 stand for wall particles (no shift, no artificial stress)
    vol, h = rng.uniform(0.8, 1.2, n), np.full(n, 1.3)
    rho, v = rng.uniform(990.0, 1010.0, n), rng.normal(size=(n, 2))
    shift = 1e-3 * rng.normal(size=(nf, 2))
    start, end, active, _, grad_weight = _fpm_pairs(x, vol, h, n)
    acc, drho, dv = np.empty((nf, 2)), np.zeros(nf), np.zeros((nf, 2))
    physics.transport_velocity(start, end, active, grad_weight, rho, v, shift, 2.0e3, nf, acc, drho, dv)
    ref_acc, ref_drho, ref_dv = naive.transport_velocity(x, v, rho, shift, vol, h, 2.0e3, nf)
    assert np.abs(ref_acc).max() > 1.0 and np.abs(ref_drho).max() > 1e-3 and np.abs(ref_dv).max() > 1e-6
    np.testing.assert_allclose(acc, ref_acc, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(drho, ref_drho, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(dv, ref_dv, rtol=1e-9, atol=1e-12)
    # with the summation density no Dρ/Dt is formed (a drho of no rows); acc and dv are the same
    acc_summed, dv_summed = np.empty((nf, 2)), np.zeros((nf, 2))
    physics.transport_velocity(start, end, active, grad_weight, rho, v, shift, 2.0e3, nf, acc_summed, np.empty(0),
                               dv_summed)
    np.testing.assert_array_equal(acc_summed, acc)
    np.testing.assert_array_equal(dv_summed, dv)


def test_bulk_viscosity_matches_the_dense_reference_and_leaves_a_divergence_free_field_alone():
    """(ζ/ρ) ∇(∇·v) by the gradient weights (physics.bulk_viscosity) against naive.bulk_viscosity (dense solves), on
    disordered particles with 9 wall particles; zero for a rigid rotation (∇·v = 0), and for v = (x², 0) near
    ∇(∇·v) = (2, 0) away from the walls (measured within 0.034 on ±0.2-spacing disorder; bound 0.05)."""
    from fpm_core.passes import _first_pass

    rng = np.random.default_rng(31)
    x = _lattice(7, 1.0) + rng.uniform(-0.2, 0.2, (49, 2))
    n, nf = len(x), 40
    vol, h = rng.uniform(0.8, 1.2, n), np.full(n, 1.3)
    start, end, active, _, grad_weight = _fpm_pairs(x, vol, h, n)

    def bulk(v, zeta=3.0):
        grad = np.empty((n, 3, 2))
        _first_pass(np.ascontiguousarray(v), np.zeros(n), np.empty(0), start, end, active, grad_weight, np.ones(n),
                    np.zeros(2), nf, n, False, grad, np.empty((0, 3)), np.empty(0), np.empty((nf, 2)))
        dv = np.zeros((nf, 2))
        physics.bulk_viscosity(start, end, active, grad_weight, grad, zeta, nf, dv)
        return dv

    v = rng.normal(size=(n, 2))
    ref = naive.bulk_viscosity(x, v, vol, h, 3.0, nf)
    assert np.abs(ref).max() > 0.1
    np.testing.assert_allclose(bulk(v), ref, rtol=1e-9, atol=1e-10)
    rotation = np.column_stack([-x[:, 1], x[:, 0]])
    assert np.abs(bulk(rotation)).max() < 1e-10
    centre = x[:nf, 0]
    interior = (centre > 2.5) & (centre < 4.5) & (x[:nf, 1] > 2.5) & (x[:nf, 1] < 4.5)  # no wall neighbour
    np.testing.assert_allclose(bulk(np.column_stack([x[:, 0] ** 2, np.zeros(n)]), 1.0)[interior],
                               np.tile([2.0, 0.0], (interior.sum(), 1)), atol=0.05)


def test_transport_velocity_background_push_is_zero_on_a_lattice_and_restores_a_displaced_particle():
    # Eq. 13 by the FPM weights' sum: on a uniform lattice Σ_j g_ij = 0; a particle moved towards a
    # neighbour is pushed back, towards where its neighbours are sparse
    x = _lattice(9, 1.0)
    n = len(x)
    centre = n // 2
    vol, h = np.ones(n), np.full(n, 1.1)
    for offset, sign in ((0.0, 0.0), (0.2, -1.0)):
        y = x.copy()
        y[centre, 0] += offset
        start, end, active, _, grad_weight = _fpm_pairs(y, vol, h, n)
        acc = np.empty((n, 2))
        physics.transport_velocity(start, end, active, grad_weight, np.ones(n), np.zeros((n, 2)),
                                   np.zeros((n, 2)), 1.0, n, acc, np.zeros(n), np.zeros((n, 2)))
        if sign == 0.0:
            assert np.abs(acc[centre]).max() < 1e-12
        else:
            assert acc[centre, 0] < -0.05 and abs(acc[centre, 1]) < 1e-12
