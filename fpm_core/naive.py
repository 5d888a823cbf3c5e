"""Slow, obvious reference versions of the fast kernels (brute force, dense, plain NumPy).

Used only by tests: the Numba code must agree with these on random inputs.
"""

from __future__ import annotations

import numpy as np

from .kernels import SUPPORT, kernel_derivative, kernel_value


def displacements(x: np.ndarray, periodic=None) -> np.ndarray:
    """d[i, j] = x_j − x_i with the minimum image on periodic axes, shape (N, N, d)."""
    d = x[None, :, :] - x[:, None, :]
    for a, axis in enumerate(periodic or [None] * x.shape[1]):
        if axis is not None:
            length = axis[1] - axis[0]
            d[:, :, a] -= length * np.floor(d[:, :, a] / length + 0.5)
    return d


def neighbour_sets(x, radius, periodic=None) -> list[set[int]]:
    """Brute-force O(N²) gather neighbours: j != i with |x_j − x_i| < radius_i."""
    x = np.asarray(x, dtype=np.float64)
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (x.shape[0],))
    r = np.linalg.norm(displacements(x, periodic), axis=2)
    np.fill_diagonal(r, np.inf)
    return [set(np.flatnonzero(r[i] < radius[i]).tolist()) for i in range(x.shape[0])]


def approximate(x, volume, f, h, method="fpm", kernel="cubic_spline", periodic=None):
    """Dense evaluation of Eqs. 10, 12–15 with np.linalg.solve per particle (NaN where singular)."""
    x = np.asarray(x, dtype=np.float64)
    n, dim = x.shape
    f2 = np.asarray(f, dtype=np.float64).reshape(n, -1)
    h = np.broadcast_to(np.asarray(h, dtype=np.float64), (n,))
    volume = np.broadcast_to(np.asarray(volume, dtype=np.float64), (n,))
    d = displacements(x, periodic)
    value = np.empty(f2.shape)
    grad = np.empty(f2.shape + (dim,))
    for i in range(n):
        r = np.linalg.norm(d[i], axis=1)
        inside = r < SUPPORT * h[i]
        dx, rr, vj, fj = d[i][inside], r[inside], volume[inside], f2[inside]
        w = kernel_value(rr, h[i], dim, kernel) * vj
        dw = kernel_derivative(rr, h[i], dim, kernel)
        with np.errstate(invalid="ignore", divide="ignore"):
            g = np.where(rr[:, None] > 0, -dw[:, None] * dx / rr[:, None], 0.0) * vj[:, None]
        basis = np.column_stack([w, g])  # (n_i, d+1): φ_M ΔV_j
        if method == "sph":
            value[i] = w @ fj
            grad[i] = (g.T @ fj).T
        elif method == "cspm":
            value[i] = (w @ fj) / w.sum()
            moments = g.T @ dx  # [β, α] = Σ ∇^β W (x_j − x_i)^α ΔV_j
            rhs = g.T @ (fj - f2[i])
            grad[i] = _solve(moments, rhs).T
        else:
            a = basis.T @ np.column_stack([np.ones(len(rr)), dx])
            sol = _solve(a, basis.T @ fj)
            value[i], grad[i] = sol[0], sol[1:].T
    shape = np.shape(f)
    return value.reshape(shape), grad.reshape(shape + (dim,))


def _solve(a, b):
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return np.full(b.shape, np.nan)


def quadratic_laplacian(x, volume, f, h, kernel="cubic_spline", periodic=None):
    """Dense kernel-weighted quadratic least-squares fit of f about each particle (2D): its Laplacian there."""
    x = np.asarray(x, dtype=np.float64)
    d = displacements(x, periodic)
    out = np.empty(len(x))
    for i in range(len(x)):
        r = np.linalg.norm(d[i], axis=1)
        inside = r < SUPPORT * h
        xi, eta = (d[i][inside] / h).T
        basis = np.column_stack([np.ones_like(xi), xi, eta, xi * xi, xi * eta, eta * eta])
        w = kernel_value(r[inside], h, 2, kernel) * volume[inside]
        coef = np.linalg.solve(basis.T @ (w[:, None] * basis), basis.T @ (w * f[inside]))
        out[i] = 2.0 * (coef[3] + coef[5]) / h**2
    return out
