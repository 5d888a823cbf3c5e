"""The solver's fused per-step loops against the unfused sequence they replace (bit for bit, or to round-off
where the fused pass sums the same terms in another order)."""

import numpy as np
import pytest

from fpm_core import naive, physics
from fpm_core.kernels import SUPPORT, kernel_derivative, kernel_value
from fpm_core.neighbours import Box, _build
from fpm_core.operators import _gradient_at
from fpm_core.passes import (
    ANTUONO,
    FOURTAKAS,
    NO_CORRECTION,
    _crossed_walls,
    _drift,
    _first_pass,
    _pair_pass,
    _state_ok,
    _viscous_pass,
)

from .pair_weights import solver_weights


def unfused_gradients(f, start, end, active, grad_weight, rows):
    out = np.zeros((f.shape[0], f.shape[1], 2))
    for i in range(rows):
        _gradient_at(i, f, start, end, active, grad_weight, out)
    return out


@pytest.mark.parametrize("viscous, density", [(False, False), (True, False), (False, True)])
def test_first_and_viscous_passes_equal_gradients_strain_rate_then_eq20(viscous, density):
    rng = np.random.default_rng(5)
    n, nf = 50, 40
    x = rng.random((n, 2))
    vol, h = np.full(n, 1.0 / n), np.full(n, 1.6 / np.sqrt(n))
    fields = rng.normal(size=(n, 4 if density else 3))  # v^x, v^y, p (, ρ)
    # the solver's weights (tested in test_solver_operators); only the passes are under test here
    start, index = _build(x, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), n)
    pairs = solver_weights(x, vol, h, np.zeros(2), start, index, weight_from=nf)
    start, end, active, gw = pairs.active_start, pairs.end, pairs.active, pairs.grad_weight
    rho = 1000.0 + rng.normal(size=n)
    body, mu = np.array([0.3, -9.81]), 1e-3 if viscous else 0.0
    grad, drho, dv = np.empty((n, fields.shape[1], 2)), np.empty(nf), np.empty((nf, 2))
    eps = np.empty((n if viscous else 0, 3))  # the strain rate, with the viscous pass only
    density_field = fields[:, 3].copy() if density else rho[:0]  # ∇ρ only where asked
    _first_pass(fields[:, :2].copy(), fields[:, 2].copy(), density_field, start, end, active, gw, rho, body, nf, n,
                not viscous, grad, eps, drho, dv)
    ref_grad = unfused_gradients(fields, start, end, active, gw, n)
    np.testing.assert_array_equal(grad, ref_grad)
    ref_drho = np.empty(nf)
    physics.continuity(rho, ref_grad[:, :2], nf, ref_drho)
    np.testing.assert_array_equal(drho, ref_drho)
    ref_dv = np.empty((nf, 2))
    if viscous:
        ref_eps = np.empty((n, 3))
        physics.strain_rate(ref_grad[:, :2], ref_eps)
        np.testing.assert_array_equal(eps, ref_eps)
        _viscous_pass(eps, start, end, active, gw, rho, grad, mu, body, nf, dv)  # ∇·ε not stored: dv bit for bit
        ref_grad_eps = unfused_gradients(ref_eps, start, end, active, gw, nf)[:nf]
        physics.momentum(rho, ref_grad[:, 2], ref_grad_eps, mu, body, nf, ref_dv)
    else:
        physics.momentum(rho, ref_grad[:, 2], np.zeros((0, 3, 2)), 0.0, body, nf, ref_dv)
    np.testing.assert_array_equal(dv, ref_dv)
    # without Eq. 20a (a drho of no rows: the summation density replaces it) the rest is the same
    grad_again, dv_again = np.empty_like(grad), np.empty_like(dv)
    _first_pass(fields[:, :2].copy(), fields[:, 2].copy(), density_field, start, end, active, gw, rho, body, nf, n,
                not viscous, grad_again, np.empty_like(eps), np.empty(0), dv_again)
    np.testing.assert_array_equal(grad_again, grad)
    if not viscous:
        np.testing.assert_array_equal(dv_again, dv)


def _fluid_and_wall(rng, n=60, nf=45):
    """Random fluid above a row of wall particles, with the solver's weights (W'/r, W ΔV and the gradient weights kept)."""
    x = np.vstack([rng.random((nf, 2)) * [1.0, 0.8] + [0.0, 0.05], np.column_stack([np.linspace(0, 1, n - nf),
                                                                                    np.zeros(n - nf)])])
    vol, h = np.full(n, 1.0 / n), np.full(n, 1.6 / np.sqrt(n))
    start, index = _build(x, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), nf)
    p = solver_weights(x, vol, h, np.zeros(2), start, index, weight_from=nf, operator_rows=nf, dw_r=True,
                       pair_weight=True)
    return x, vol, h, p.active_start, p.end, p.active, p.dw_r, p.pair_weight, p.grad_weight


def test_weights_keep_the_kernel_derivative_over_r_of_each_active_pair():
    x, vol, h, start, end, active, dw_r, pair_weight, _ = _fluid_and_wall(np.random.default_rng(3))
    for i in range(45):
        j = active[start[i]:end[i]]
        r = np.linalg.norm(x[j] - x[i], axis=1)
        expected = kernel_derivative(r, h[i], 2) / r  # q = r/h here, r·(1/h) there: W' → 0 at the rim
        np.testing.assert_allclose(dw_r[start[i]:end[i]], expected, rtol=1e-12, atol=1e-14 * np.abs(expected).max())
        np.testing.assert_allclose(pair_weight[start[i]:end[i]], kernel_value(r, h[i], 2) * vol[j], rtol=1e-12,
                                   atol=1e-14 * vol[j].max() * kernel_value(np.zeros(1), h[i], 2)[0])


@pytest.mark.parametrize("symmetric, delta, correction, alpha, wall_alpha, strength, self_coupling", [
    (False, 0.1, "none", 0.2, 0.2, 3.0, False), (True, 0.1, "none", 0.2, 0.0, 3.0, False),
    (False, 0.1, "fourtakas", 0.2, 0.05, 3.0, True),  # the dam break's set
    (False, 0.1, "antuono", 0.0, 0.1, 0.0, False), (False, 0.0, "none", 0.0, 0.0, 0.0, False),
    (False, 0.0, "none", 0.0, 0.0, 3.0, False),  # the wall force alone
    (False, 0.0, "none", 0.0, 0.0, 0.0, True)])  # the reversed self-coupling alone
def test_pair_pass_equals_the_dense_references(symmetric, delta, correction, alpha, wall_alpha, strength,
                                               self_coupling):
    rng = np.random.default_rng(11)
    x, vol, h, start, end, active, dw_r, pair_weight, gw = _fluid_and_wall(rng)
    n, nf, length, c, body = len(x), 45, np.zeros(2), 30.0, np.array([0.3, -9.81])
    cutoff, n1, n2, rho0, gamma = 0.1, 12, 4, 1000.0, 7.0
    rho = 1000.0 + 5.0 * rng.normal(size=n)
    p, v = 1e4 * rng.random(n), rng.normal(size=(n, 2))
    grad_rho = rng.normal(size=(n, 2)) * 50.0
    surface = rng.random(nf) < 0.3
    drho, dv = rng.normal(size=nf), rng.normal(size=(nf, 2))
    # ∇p: written by the symmetric term, read (at the neighbours) by the self-coupling; never both (spec.py)
    grad_p = rng.normal(size=(nf, 2)) * 1e4 if self_coupling else np.zeros((nf, 2))
    ref_drho, ref_dv, ref_grad_p = drho.copy(), dv.copy(), grad_p.copy()
    if symmetric:
        physics.sph_symmetric_pressure_gradient(x, length, start, end, active, p, rho, vol, h, 0, nf, ref_grad_p)
        physics.momentum(rho, ref_grad_p, np.zeros((0, 3, 2)), 0.0, body, nf, ref_dv)
    if delta:
        ref_drho += naive.density_diffusion(x, rho, vol, h, c, delta, nf, correction=correction, body_force=body,
                                            rho0=rho0, gamma=gamma, grad_rho=grad_rho)
    if strength:
        wall_force = naive.repulsive_force(x, nf, strength, cutoff, n1, n2)
        assert np.count_nonzero(wall_force[:, 1]) > 0  # some fluid particles are inside the cutoff
        ref_dv += wall_force
    if alpha or wall_alpha:
        ref_dv += naive.artificial_viscosity(x, v, rho, vol, h, c, alpha, nf, wall_alpha=wall_alpha)
    if self_coupling:
        coupling = naive.pressure_self_coupling(x, p, grad_p, rho, vol, h, surface, nf)
        assert np.abs(coupling).max() > 1e-3 * np.abs(ref_dv).max()  # far above the tolerance below
        ref_dv += coupling
    ref_drho[surface] = 0.0
    mode = {"none": NO_CORRECTION, "fourtakas": FOURTAKAS, "antuono": ANTUONO}[correction]
    _pair_pass(x, v, length, start, end, active, dw_r, p, rho, vol, h, c, body, nf, symmetric, delta, mode, rho0,
               gamma, body, grad_rho, alpha, wall_alpha, strength, cutoff, n1, n2, surface, self_coupling, gw,
               pair_weight, grad_p, drho, dv)
    # the same terms, summed in another order (the dense references over all pairs)
    np.testing.assert_allclose(grad_p, ref_grad_p, rtol=1e-12, atol=1e-12 * np.abs(ref_grad_p).max(initial=1.0))
    np.testing.assert_allclose(dv, ref_dv, rtol=1e-12, atol=1e-12 * np.abs(ref_dv).max())
    np.testing.assert_allclose(drho, ref_drho, rtol=1e-12, atol=1e-12 * np.abs(ref_drho).max())
    assert np.all(drho[surface] == 0.0)


@pytest.mark.parametrize("correction", ["fourtakas", "antuono"])
def test_corrected_density_diffusion_leaves_a_column_at_rest_alone(correction):
    # the hydrostatic ρ on a lattice (Tait): at the top rows, where the support is cut, the plain term is
    # large (the flaw: it diffuses the hydrostatic gradient); both corrections remove its linear part, so
    # what is left is the curvature of ρ(depth), ~1 % of it here (ρ''Δz/ρ' ≈ 6 g Δz/c²)
    dx, nx, ny, c, rho0, gamma, g = 0.1, 8, 8, 20.0, 1000.0, 7.0, 9.81
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * dx, (np.arange(ny) + 0.5) * dx, indexing="ij")
    x = np.column_stack([gx.ravel(), gy.ravel()])
    depth = ny * dx - x[:, 1]
    b = rho0 * c * c / gamma
    rho = rho0 * (1.0 + physics.hydrostatic_pressure(depth, g, rho0, c, gamma, True) / b) ** (1.0 / gamma)
    # dρ/dy = −ρ g dρ/dp (at rest ∇p = ρ F), the renormalised gradient Antuono's term would see
    grad_rho = np.column_stack([np.zeros(len(x)), -rho * g / (c * c * (rho / rho0) ** (gamma - 1.0))])
    h, vol = np.full(len(x), 1.3 * dx), np.full(len(x), dx * dx)
    plain = naive.density_diffusion(x, rho, vol, h, c, 0.1, len(x))
    fixed = naive.density_diffusion(x, rho, vol, h, c, 0.1, len(x), correction=correction, body_force=(0.0, -g),
                                    rho0=rho0, gamma=gamma, grad_rho=grad_rho)
    top = x[:, 1] > (ny - 1) * dx
    assert np.abs(plain[top]).min() > 0.1  # kg/m³/s
    assert np.abs(fixed).max() < 0.02 * np.abs(plain[top]).min()


def test_crossed_walls_flags_a_path_through_a_segment_only():
    walls = np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]])
    before = np.array([[0.5, 0.1], [0.5, 0.1], [1.5, 0.1], [0.5, 0.1], [0.2, -0.1]])
    after = np.array([[0.5, -0.1], [0.5, 0.05], [1.5, -0.1], [0.9, 0.0], [0.4, 0.2]])
    crossed = np.zeros(len(before), dtype=bool)
    # through / stays above / beside the segment's end / touches the line without crossing / back up through
    assert _crossed_walls(before, after, np.zeros(2), *walls, crossed) == 2
    np.testing.assert_array_equal(crossed, [True, False, False, False, True])
    periodic = np.array([1.0, 0.0])  # a wrap along x is a short step across the box edge, not a sweep
    assert _crossed_walls(np.array([[0.95, 0.1]]), np.array([[0.05, 0.1]]), periodic, *walls, crossed[:1]) == 0


def test_drift_equals_numpy_update_and_wrap():
    rng = np.random.default_rng(2)
    box = Box.from_periodic([(0.0, 1.0), None], 2)
    x = box.wrap(rng.random((30, 2)) * [1.0, 2.0])
    moved = rng.normal(size=(20, 2)) * 1e-3
    v = rng.normal(size=(20, 2))
    dt = 0.05
    ref_x, ref_moved = x.copy(), moved.copy()
    ref_moved += dt * v
    ref_x[:20] += dt * v
    ref_x = box.wrap(ref_x)
    worst = _drift(x, moved, v, dt, box.lo, box.length)
    np.testing.assert_array_equal(x, ref_x)
    np.testing.assert_array_equal(moved, ref_moved)
    assert worst == pytest.approx(np.max(np.einsum("ij,ij->i", ref_moved, ref_moved)), rel=1e-15)


def test_state_ok_flags_each_failure():
    n, nf = 6, 4
    rho, v, x = np.full(n, 1000.0), np.zeros((n, 2)), np.full((n, 2), 0.5)
    lo, hi = np.zeros(2), np.ones(2)
    assert _state_ok(rho, v, x, nf, 1000.0, 0.5, lo, hi)
    x[5, 0] = 5.0  # a wall particle: not checked
    assert _state_ok(rho, v, x, nf, 1000.0, 0.5, lo, hi)
    for array, index, value in [(rho, 1, np.nan), (v, (2, 1), np.inf), (x, (3, 0), np.nan), (rho, 0, 1600.0),
                                (x, (1, 1), -0.1), (x, (2, 0), 1.1)]:
        old = array[index]
        array[index] = value
        assert not _state_ok(rho, v, x, nf, 1000.0, 0.5, lo, hi)
        array[index] = old


def test_upwind_dissipation_equals_the_dense_reference_and_vanishes_on_linear_fields():
    rng = np.random.default_rng(7)
    x, vol, h, start, end, active, _, _, gw = _fluid_and_wall(rng)
    n, nf = len(x), 45
    dense = np.zeros((n, n, 2))
    for i in range(nf):
        dense[i, active[start[i]:end[i]]] = gw[start[i]:end[i]]
    v, rho = rng.normal(size=(n, 2)), 1000.0 + rng.normal(size=n)
    grad = rng.normal(size=(n, 4, 2))
    theta = 0.7
    drho, dv = rng.normal(size=nf), rng.normal(size=(nf, 2))
    ref_drho, ref_dv = naive.upwind_dissipation(x, v, rho, grad, dense, nf, theta)
    ref_drho += drho
    ref_dv += dv
    physics.upwind_dissipation(x, np.zeros(2), v, rho, grad, start, end, active, gw, nf, theta, drho, dv)
    np.testing.assert_allclose(drho, ref_drho, rtol=1e-12, atol=1e-12 * np.abs(ref_drho).max())
    np.testing.assert_allclose(dv, ref_dv, rtol=1e-12, atol=1e-12 * np.abs(ref_dv).max())
    # on linear fields with their exact gradients every reconstructed jump is zero: no dissipation
    a = np.array([[0.3, -1.2], [2.0, 0.5], [4.0, -3.0]])  # ∇v^x, ∇v^y, ∇ρ
    v_lin, rho_lin = x @ a[:2].T, 1000.0 + x @ a[2]
    grad_lin = np.repeat(np.array([a[0], a[1], [0.0, 0.0], a[2]])[None], n, axis=0)
    drho0, dv0 = np.zeros(nf), np.zeros((nf, 2))
    physics.upwind_dissipation(x, np.zeros(2), v_lin, rho_lin, grad_lin, start, end, active, gw, nf, 1.0, drho0, dv0)
    assert np.abs(dv0).max() < 1e-9 and np.abs(drho0).max() < 1e-9
