"""The solver's pair passes: each loops once over the active pairs and applies the per-particle
equations of physics.py to the sums, so a step makes few parallel regions and memory sweeps."""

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
