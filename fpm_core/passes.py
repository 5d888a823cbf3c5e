"""The solver's per-step loops. The pair passes loop once over the active pairs and apply the
per-particle equations of physics.py to the sums, so a step makes few parallel regions and
memory sweeps; the others replace chains of NumPy temporaries in the leapfrog and its checks."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .operators import _gradient_at
from .physics import (
    _artificial_viscosity_pair,
    _continuity_at,
    _density_diffusion_pair,
    _minimum_image,
    _momentum_at,
    _repulsive_pair,
    _sph_pressure_pair,
)


@njit(cache=True, parallel=True)
def _first_pass(f, start, end, active, grad_weight, rho, body_force, fluid_count, rows, inviscid, grad, drho, dv):
    """∇ of every column of f (v^x, v^y, p, …) at particles i < rows; Eq. 20a, and Eq. 20b if inviscid, for the fluid."""
    dim = grad.shape[2]
    grad_p = grad[:, dim]
    no_eps = np.empty((0, 1, 1))
    for i in prange(rows):
        _gradient_at(i, f, start, end, active, grad_weight, grad)
        if i < fluid_count:
            drho[i] = _continuity_at(i, rho, grad)
            if inviscid:
                _momentum_at(i, rho, grad_p, no_eps, 0.0, body_force, False, dv)


@njit(cache=True, parallel=True)
def _viscous_pass(eps, start, end, active, grad_weight, rho, grad, mu, body_force, fluid_count, grad_eps, dv):
    """∇ε (Eq. 21 nested in Eq. 20b) and Eq. 20b at the fluid particles; ∇p from the first pass."""
    grad_p = grad[:, grad.shape[2]]
    for i in prange(fluid_count):
        _gradient_at(i, eps, start, end, active, grad_weight, grad_eps)
        _momentum_at(i, rho, grad_p, grad_eps, mu, body_force, True, dv)


@njit(cache=True, parallel=True)
def _pair_pass(x, v, length, start, end, active, dw_r, p, rho, volume, h, c, body_force, fluid_count, symmetric, delta,
               alpha, strength, cutoff, n1, n2, surface, grad_p, drho, dv):
    """The pair terms a spec declares, in one sweep over each fluid particle's active pairs (2D).

    symmetric: Monaghan's ∇p (physics.sph_symmetric_pressure_gradient) into grad_p, then Eq. 20b
    into dv; delta > 0: δ-SPH into drho; strength > 0: the wall force (Section 5.1); alpha > 0:
    artificial viscosity, both added to dv (the pair formulas are physics._*_pair; dense
    references in naive.py); last, ρ̇ = 0 where surface. W'/r of every pair comes from the weights (dw_r), so
    a pair's distance and kernel are evaluated once per step.
    """
    no_eps = np.empty((0, 1, 1))
    for i in prange(fluid_count):
        h_i, rho_i = h[i], rho[i]
        p_rho2 = p[i] / (rho_i * rho_i)
        gpx = gpy = fx = fy = diffusion = 0.0
        for k in range(start[i], end[i]):
            j = active[k]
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
                term = _density_diffusion_pair(rho_i, rho[j], volume[j], dw_r[k])
                diffusion += term if j < fluid_count else 0.0
            if strength > 0.0 and j >= fluid_count:
                f += _repulsive_pair(r2, strength, cutoff, n1, n2)
            if alpha > 0.0:
                vx = (v[i, 0] - v[j, 0]) * dx + (v[i, 1] - v[j, 1]) * dy
                term = _artificial_viscosity_pair(vx, r2, rho_i, rho[j], volume[j], h_i, c, alpha, dw_r[k])
                f -= term if vx < 0.0 else 0.0  # r = 0: W'/r = 0
            fx += f * dx
            fy += f * dy
        if symmetric:
            grad_p[i, 0], grad_p[i, 1] = gpx, gpy
            _momentum_at(i, rho, grad_p, no_eps, 0.0, body_force, False, dv)
        dv[i, 0] += fx
        dv[i, 1] += fy
        if delta > 0.0:
            drho[i] += delta * h_i * c * diffusion
        if surface[i]:
            drho[i] = 0.0


@njit(cache=True)
def _kick(rho_half, v_half, drho, dv, dt, surface, rho0):
    """Eqs. 22/24: ρ and v of the fluid += dt (Dρ/Dt, Dv/Dt), in place; ρ = ρ0 on the free surface (with p = p(ρ0))."""
    for i in range(rho_half.shape[0]):
        rho_half[i] = rho0 if surface[i] else rho_half[i] + dt * drho[i]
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
