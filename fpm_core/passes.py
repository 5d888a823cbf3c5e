"""The solver's per-step loops. The pair passes loop once over the active pairs and apply the
per-particle equations of physics.py to the sums, so a step makes few parallel regions and
memory sweeps; the others replace chains of NumPy temporaries in the leapfrog and its checks."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .physics import (
    _artificial_viscosity_pair,
    _continuity_at,
    _density_diffusion_pair,
    _hydrostatic_slope,
    _minimum_image,
    _momentum_at,
    _repulsive_pair,
    _strain_divergence_2d,
    _self_coupling_factor,
    _sph_pressure_pair,
    _strain_rate_at,
)


@njit(cache=True, inline="always")
def _first_gradients_2d(i, v, p, density, start, end, active, grad_weight, grad):
    """grad[i] = ∇(v^x, v^y, p, and ρ if density has rows) at particle i, Σ_j g_ij (f_j − f_i) over the active
    pairs: one sweep for all fields, each summed in the order operators._gradient_at sums it (bit for bit)."""
    vx, vy, p_i = v[i, 0], v[i, 1], p[i]
    with_density = density.shape[0] > 0
    rho_i = density[i] if with_density else 0.0
    vx_x = vx_y = vy_x = vy_y = p_x = p_y = rho_x = rho_y = 0.0
    for k in range(start[i], end[i]):
        j = active[k]
        wx, wy = grad_weight[k, 0], grad_weight[k, 1]
        d = v[j, 0] - vx
        vx_x += d * wx
        vx_y += d * wy
        d = v[j, 1] - vy
        vy_x += d * wx
        vy_y += d * wy
        d = p[j] - p_i
        p_x += d * wx
        p_y += d * wy
        if with_density:
            d = density[j] - rho_i
            rho_x += d * wx
            rho_y += d * wy
    grad[i, 0, 0], grad[i, 0, 1] = vx_x, vx_y
    grad[i, 1, 0], grad[i, 1, 1] = vy_x, vy_y
    grad[i, 2, 0], grad[i, 2, 1] = p_x, p_y
    if with_density:
        grad[i, 3, 0], grad[i, 3, 1] = rho_x, rho_y


@njit(cache=True, parallel=True)
def _first_pass(v, p, density, start, end, active, grad_weight, rho, body_force, fluid_count, rows, inviscid, grad,
                eps, drho, dv):
    """∇v, ∇p (and ∇ρ of density if it has rows) at particles i < rows (2D); the strain rate (Eqs. 19/21) into
    eps if it has rows; Eq. 20a into drho if it has rows (none: the summation density replaces it), and Eq. 20b
    if inviscid, for the fluid."""
    dim = grad.shape[2]
    grad_p = grad[:, dim]
    no_eps = np.empty((0, 1, 1))
    strain = eps.shape[0] > 0
    continuity = drho.shape[0] > 0
    for i in prange(rows):
        _first_gradients_2d(i, v, p, density, start, end, active, grad_weight, grad)
        if strain:
            _strain_rate_at(i, grad, dim, eps)
        if i < fluid_count:
            if continuity:
                drho[i] = _continuity_at(i, rho, grad)
            if inviscid:
                _momentum_at(i, rho, grad_p, no_eps, 0.0, body_force, False, dv)


@njit(cache=True, parallel=True)
def _viscous_pass(eps, start, end, active, grad_weight, rho, grad, mu, body_force, fluid_count, dv):
    """∇·ε (Eq. 21 nested in Eq. 20b) and Eq. 20b at the fluid particles (2D); ∇p from the first pass."""
    grad_p = grad[:, 2]
    no_eps = np.empty((0, 1, 1))
    for i in prange(fluid_count):
        div_x, div_y = _strain_divergence_2d(i, eps, start, end, active, grad_weight)
        _momentum_at(i, rho, grad_p, no_eps, 0.0, body_force, False, dv)
        scale = mu * (1.0 / rho[i])  # as _momentum_at's viscous term: bit for bit
        dv[i, 0] += scale * div_x
        dv[i, 1] += scale * div_y


NO_CORRECTION, FOURTAKAS, ANTUONO = 0, 1, 2
"""Values of the pair pass's ``correction`` (spec.DeltaSPH.correction)."""


@njit(cache=True, parallel=True)
def _pair_pass(x, v, length, start, end, active, dw_r, p, rho, volume, h, c, body_force, fluid_count, symmetric, delta,
               correction, rho0, gamma, held_force, grad_rho, alpha, wall_alpha, strength, cutoff, n1, n2, surface,
               self_coupling, grad_weight, pair_weight, grad_p, drho, dv):
    """The pair terms a spec declares, in one sweep over each fluid particle's active pairs (2D).

    symmetric: Monaghan's ∇p (physics.sph_symmetric_pressure_gradient) into grad_p, then Eq. 20b
    into dv; delta > 0: δ-SPH into drho, its density jump less the hydrostatic part (correction
    FOURTAKAS, of the body force held by pressure, held_force; slope from ρ0, c, γ) or the linear
    part (ANTUONO, from grad_rho); strength > 0: the
    wall force (Section 5.1); alpha, wall_alpha > 0: artificial viscosity between fluid particles,
    and between fluid and wall particles, both added to dv (the pair formulas are physics._*_pair; dense
    references in naive.py); self_coupling: the difference-form ∇p's self-coupling reversed
    (physics._self_coupling_factor, from G_i = Σ_j g_ij of grad_weight and p̂_i over the fluid pairs'
    W_ij ΔV_j, pair_weight, and ∇p_j read from grad_p; not on the surface); last, ρ̇ = 0 where surface.
    W'/r and W_ij ΔV_j of every pair come from the weights (dw_r, pair_weight), so a pair's distance
    and kernel are evaluated once per step.
    """
    no_eps = np.empty((0, 1, 1))
    viscous = alpha > 0.0 or wall_alpha > 0.0
    fluid_pairs = symmetric or delta > 0.0 or viscous or self_coupling  # else only the wall force, at walls
    for i in prange(fluid_count):
        h_i, rho_i = h[i], rho[i]
        p_rho2 = p[i] / (rho_i * rho_i)
        slope = _hydrostatic_slope(rho_i, rho0, c, gamma) if correction == FOURTAKAS else 0.0
        fx_h, fy_h = slope * held_force[0], slope * held_force[1]
        gpx = gpy = fx = fy = diffusion = 0.0
        g_self_x = g_self_y = p_hat_sum = w_sum = 0.0  # G_i and the sums of p̂_i (self_coupling)
        for k in range(start[i], end[i]):
            j = active[k]
            fluid_j = j < fluid_count
            if fluid_j and not fluid_pairs:
                continue
            dx = _minimum_image(x[i, 0] - x[j, 0], length[0])
            dy = _minimum_image(x[i, 1] - x[j, 1], length[1])
            r2 = dx * dx + dy * dy
            f = 0.0  # the pair's share of dv_i, along x_i − x_j
            if symmetric:
                g = _sph_pressure_pair(rho_i, rho[j], volume[j], p_rho2, p[j], dw_r[k])
                gpx += g * dx
                gpy += g * dy
            # selects, not branches, on the pair's kind and approach (unpredictable in a splash)
            if delta > 0.0:
                jump = rho[j] - rho_i + fx_h * dx + fy_h * dy  # less ρ_j^H − ρ_i^H = slope F·(x_j − x_i)
                if correction == ANTUONO and fluid_j:  # uniform over a run: predicted
                    jump += 0.5 * ((grad_rho[i, 0] + grad_rho[j, 0]) * dx + (grad_rho[i, 1] + grad_rho[j, 1]) * dy)
                term = _density_diffusion_pair(jump, volume[j], dw_r[k])
                diffusion += term if fluid_j else 0.0
            if strength > 0.0 and not fluid_j:
                f += _repulsive_pair(r2, strength, cutoff, n1, n2)
            if viscous:
                vx = (v[i, 0] - v[j, 0]) * dx + (v[i, 1] - v[j, 1]) * dy
                alpha_ij = alpha if fluid_j else wall_alpha
                term = _artificial_viscosity_pair(vx, r2, rho_i, rho[j], volume[j], h_i, c, alpha_ij, dw_r[k])
                f -= term if vx < 0.0 else 0.0  # r = 0: W'/r = 0
            if self_coupling:
                g_self_x += grad_weight[k, 0]
                g_self_y += grad_weight[k, 1]
                w = pair_weight[k]
                if fluid_j and w != 0.0:
                    p_hat_sum += w * (p[j] + grad_p[j, 0] * dx + grad_p[j, 1] * dy)
                    w_sum += w
            fx += f * dx
            fy += f * dy
        if symmetric:
            grad_p[i, 0], grad_p[i, 1] = gpx, gpy
            _momentum_at(i, rho, grad_p, no_eps, 0.0, body_force, False, dv)
        dv[i, 0] += fx
        dv[i, 1] += fy
        if self_coupling and not surface[i] and w_sum != 0.0:
            f_self = _self_coupling_factor(p[i], rho_i, p_hat_sum, w_sum)
            dv[i, 0] -= f_self * g_self_x
            dv[i, 1] -= f_self * g_self_y
        if delta > 0.0:
            drho[i] += delta * h_i * c * diffusion
        if surface[i]:
            drho[i] = 0.0


@njit(cache=True)
def _kick(rho_half, v_half, drho, dv, dt, surface, rho_surface):
    """Eqs. 22/24: ρ and v of the fluid += dt (Dρ/Dt, Dv/Dt), in place; ρ = rho_surface on the free surface."""
    for i in range(rho_half.shape[0]):
        rho_half[i] = rho_surface[i] if surface[i] else rho_half[i] + dt * drho[i]
        for a in range(v_half.shape[1]):
            v_half[i, a] += dt * dv[i, a]


@njit(cache=True)
def _predict(rho_half, v_half, drho, dv, half_dt, rho, v):
    """Eq. 23: ρ and v at the full step, half_dt = dt/2 on from the half step, into the fluid rows of rho and v."""
    for i in range(rho_half.shape[0]):
        rho[i] = rho_half[i] + half_dt * drho[i]
        for a in range(v_half.shape[1]):
            v[i, a] = v_half[i, a] + half_dt * dv[i, a]


@njit(cache=True)
def _drift(x, moved, v_half, dt, lo, length):
    """x += dt v and moved += dt v for the fluid rows, folded into the periodic box; returns max |moved|²."""
    dim = x.shape[1]
    worst = 0.0
    for i in range(v_half.shape[0]):
        m2 = 0.0
        for a in range(dim):
            step = dt * v_half[i, a]
            moved[i, a] += step
            m2 += moved[i, a] * moved[i, a]
            xa = x[i, a] + step
            if length[a] > 0.0:  # as Box.wrap
                xa = lo[a] + np.mod(xa - lo[a], length[a])
            x[i, a] = xa
        worst = max(worst, m2)
    return worst


@njit(cache=True)
def _state_ok(rho, v, x, fluid_count, rho0, max_deviation, lo, hi):
    """True if every fluid particle is finite, within max_deviation of rho0 and inside [lo, hi] (FlowSolver.check)."""
    dim = x.shape[1]
    for i in range(fluid_count):
        if not np.isfinite(rho[i]) or abs(rho[i] / rho0 - 1.0) > max_deviation:
            return False
        for a in range(dim):
            if not (np.isfinite(v[i, a]) and np.isfinite(x[i, a])) or x[i, a] < lo[a] or x[i, a] > hi[a]:
                return False
    return True


@njit(cache=True)
def _crossed_walls(x_before, x, length, wall_start, wall_end, crossed):
    """crossed[i] = True where fluid particle i moved from x_before to x (minimum image) across a wall
    segment (wall_start[k] → wall_end[k]); returns how many did. A proper crossing: the path's ends on
    strictly opposite sides of the segment's line and the segment's ends on opposite sides of the path."""
    count = 0
    for i in range(x_before.shape[0]):
        px, py = x_before[i, 0], x_before[i, 1]
        qx = px + _minimum_image(x[i, 0] - px, length[0])
        qy = py + _minimum_image(x[i, 1] - py, length[1])
        hit = False
        for k in range(wall_start.shape[0]):
            ax, ay = wall_start[k, 0], wall_start[k, 1]
            ex, ey = wall_end[k, 0] - ax, wall_end[k, 1] - ay
            side_p = ex * (py - ay) - ey * (px - ax)
            side_q = ex * (qy - ay) - ey * (qx - ax)
            if side_p * side_q >= 0.0:
                continue
            dx, dy = qx - px, qy - py
            side_a = dx * (ay - py) - dy * (ax - px)
            side_b = dx * (ay + ey - py) - dy * (ax + ex - px)
            if side_a * side_b <= 0.0:
                hit = True
                break
        crossed[i] = hit
        count += hit
    return count
