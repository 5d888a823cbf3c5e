"""The solver's per-step loops. The pair passes loop once over the active pairs and apply the
per-particle equations of physics.py to the sums, so a step makes few parallel regions and
memory sweeps; the others replace chains of NumPy temporaries in the leapfrog and its checks."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .operators import _gradient_at
from .physics import _continuity_at, _momentum_at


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
