"""Slow, obvious reference versions of the fast kernels (brute force, dense, plain NumPy).

Used only by tests: the Numba code must agree with these on random inputs.
"""

from __future__ import annotations

import numpy as np

from .kernels import SUPPORT, kernel_derivative, kernel_value


def wendland_c4(r, h, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(W, dW/dr) of Wendland's C4 kernel as Dehnen & Aly (2012, Table 1) write it: radius H = 2h, x = r/H,
    (1 − x)⁵(1 + 5x + 8x²)·3/(2H) in 1D, (1 − x)⁶(1 + 6x + 35x²/3)·9/(πH²) in 2D and 495/(32πH³) in 3D."""
    big_h = 2.0 * np.asarray(h, dtype=np.float64)
    x = np.asarray(r, dtype=np.float64) / big_h
    inside = x < 1.0
    t = np.where(inside, 1.0 - x, 0.0)
    if dim == 1:
        norm = 1.5 / big_h
        w = norm * t**5 * (1.0 + 5.0 * x + 8.0 * x**2)
        dw_dx = norm * (-5.0 * t**4 * (1.0 + 5.0 * x + 8.0 * x**2) + t**5 * (5.0 + 16.0 * x))
    else:
        norm = 9.0 / (np.pi * big_h**2) if dim == 2 else 495.0 / (32.0 * np.pi * big_h**3)
        w = norm * t**6 * (1.0 + 6.0 * x + 35.0 / 3.0 * x**2)
        dw_dx = norm * (-6.0 * t**5 * (1.0 + 6.0 * x + 35.0 / 3.0 * x**2) + t**6 * (6.0 + 70.0 / 3.0 * x))
    return w, dw_dx / big_h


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


def _fluid_pairs(x, h, fluid_count, periodic):
    """Per fluid particle i: x_i − x_j, r and the indices j ≠ i with r < 2h_i (all particles)."""
    d = -displacements(x, periodic)  # x_i − x_j
    r = np.linalg.norm(d, axis=2)
    for i in range(fluid_count):
        j = np.flatnonzero((r[i] < SUPPORT * h[i]) & (np.arange(len(x)) != i))
        yield i, d[i, j], r[i, j], j


def density_diffusion(x, rho, volume, h, c, delta, fluid_count, periodic=None, kernel="cubic_spline",
                      correction="none", body_force=(0.0, 0.0), rho0=1000.0, gamma=7.0, grad_rho=None):
    """δ-SPH: δ h c Σ_j ψ_ij (x_j − x_i)·∇_i W_ij / r² ΔV_j over fluid j (Molteni & Colagrossi 2009).

    ψ_ij = 2(ρ_j − ρ_i) ("none"); less 2 (ρ_i/c_i²) F·(x_j − x_i), c_i² = c² (ρ_i/ρ0)^(γ−1) ("fourtakas",
    Fourtakas et al. 2019, ρ_i for their ρ0); less (∇ρ_i + ∇ρ_j)·(x_j − x_i) ("antuono", Antuono et al. 2010).
    """
    out = np.zeros(fluid_count)
    for i, xij, r, j in _fluid_pairs(x, h, fluid_count, periodic):
        fluid = j < fluid_count
        xij, r, j = xij[fluid], r[fluid], j[fluid]
        grad_w = kernel_derivative(r, h[i], x.shape[1], kernel)[:, None] * xij / r[:, None]
        xji_dot = np.einsum("ka,ka->k", -xij, grad_w)
        psi = 2.0 * (rho[j] - rho[i])
        if correction == "fourtakas":
            c2_i = c * c * (rho[i] / rho0) ** (gamma - 1.0)
            psi -= 2.0 * rho[i] / c2_i * (-xij @ np.asarray(body_force))
        elif correction == "antuono":
            psi -= np.einsum("ka,ka->k", grad_rho[i] + grad_rho[j], -xij)
        out[i] = delta * h[i] * c * np.sum(psi * xji_dot / r**2 * volume[j])
    return out


def artificial_viscosity(x, v, rho, volume, h, c, alpha, fluid_count, periodic=None, kernel="cubic_spline",
                         wall_alpha=None):
    """Monaghan (1992): −Σ_j m_j Π_ij ∇_i W_ij, Π_ij = −α c h v_ij·x_ij / (ρ̄ (r² + 0.01h²)) where v_ij·x_ij < 0
    (α = wall_alpha for wall j; None: alpha)."""
    out = np.zeros((fluid_count, x.shape[1]))
    for i, xij, r, j in _fluid_pairs(x, h, fluid_count, periodic):
        a = np.where(j < fluid_count, alpha, alpha if wall_alpha is None else wall_alpha)
        vx = np.einsum("ka,ka->k", v[i] - v[j], xij)
        pi_ij = np.where(vx < 0.0, -a * c * h[i] * vx / (0.5 * (rho[i] + rho[j]) * (r**2 + 0.01 * h[i] ** 2)), 0.0)
        grad_w = kernel_derivative(r, h[i], x.shape[1], kernel)[:, None] * xij / r[:, None]
        out[i] = -np.sum((rho[j] * volume[j] * pi_ij)[:, None] * grad_w, axis=0)
    return out


def repulsive_force(x, fluid_count, strength, cutoff, n1, n2, periodic=None):
    """Section 5.1: Σ over wall particles j with r < r0 of D [(r0/r)^n1 − (r0/r)^n2] (x_i − x_j)/r²."""
    d = -displacements(x, periodic)
    r = np.linalg.norm(d, axis=2)
    out = np.zeros((fluid_count, x.shape[1]))
    for i in range(fluid_count):
        j = fluid_count + np.flatnonzero(r[i, fluid_count:] < cutoff)
        q = cutoff / r[i, j]
        out[i] = np.sum((strength * (q**n1 - q**n2) / r[i, j] ** 2)[:, None] * d[i, j], axis=0)
    return out


def kernel_continuity(x, v, rho, volume, h, fluid_count, periodic=None, kernel="cubic_spline"):
    """Eq. 20a in the kernel form: Dρ_i/Dt = ρ_i Σ_j (v_i − v_j)·∇_i W_ij ΔV_j over every j ≠ i within 2h_i."""
    out = np.zeros(fluid_count)
    for i, xij, r, j in _fluid_pairs(x, h, fluid_count, periodic):
        grad_w = kernel_derivative(r, h[i], x.shape[1], kernel)[:, None] * xij / r[:, None]
        out[i] = rho[i] * np.sum(np.einsum("ka,ka->k", v[i] - v[j], grad_w) * volume[j])
    return out


def number_density(x, volume0, h, surface, fluid_count, periodic=None, kernel="cubic_spline"):
    """Σ_j W_ij ΔV_j⁰ over all j (self included) at each fluid particle; NaN on or next to the free surface."""
    r = np.linalg.norm(displacements(x, periodic), axis=2)
    out = np.empty(fluid_count)
    for i in range(fluid_count):
        near = r[i] < SUPPORT * h[i]
        out[i] = np.sum(kernel_value(r[i, near], h[i], x.shape[1], kernel) * volume0[near])
        fluid_near = near[:fluid_count]
        if surface[i] or surface[fluid_near].any():
            out[i] = np.nan
    return out


def pressure_self_coupling(x, p, grad_p, rho, volume, h, surface, fluid_count, method="fpm", kernel="cubic_spline",
                           periodic=None):
    """Dense Dv_i/Dt change −2 (p_i − p̂_i) G_i / ρ_i, G_i = −∂∇f_i/∂f_i of the dense gradient (f = 1 at i only),
    p̂_i the W ΔV average over fluid j ≠ i of p_j + ∇p_j·(x_i − x_j); 0 on the surface."""
    n = x.shape[0]
    d = displacements(x, periodic)
    r = np.linalg.norm(d, axis=2)
    out = np.zeros((fluid_count, x.shape[1]))
    for i in range(fluid_count):
        if surface[i]:
            continue
        unit = np.zeros(n)
        unit[i] = 1.0
        g_self = -approximate(x, volume, unit, h, method, kernel, periodic)[1][i]
        near = (r[i, :fluid_count] < SUPPORT * h[i]) & (np.arange(fluid_count) != i)
        w = kernel_value(r[i, :fluid_count][near], h[i], x.shape[1], kernel) * volume[:fluid_count][near]
        p_hat = np.sum(w * (p[:fluid_count][near] - np.einsum("ja,ja->j", grad_p[:fluid_count][near],
                                                               d[i, :fluid_count][near]))) / w.sum()
        out[i] = -2.0 * (p[i] - p_hat) * g_self / rho[i]
    return out


def upwind_dissipation(x, v, rho, grad, gradient_weights, fluid_count, theta):
    """θ Σ_j |v_i·g_ij| (f_j − f_i − ½(∇f_i + ∇f_j)·(x_j − x_i)) over fluid j ≠ i, for f = v^x, v^y, ρ.

    ``gradient_weights[i, j]`` = g_ij (zero where j is not a neighbour), ``grad[i]`` rows ∇v^x, ∇v^y, ∇p, ∇ρ.
    Returns (Δ∂ρ/∂t, Δ∂v/∂t) of the fluid particles.
    """
    fields = np.column_stack([v, rho])
    grads = np.concatenate([grad[:, :2], grad[:, 3:4]], axis=1)  # ∇v^x, ∇v^y, ∇ρ
    out = np.zeros((fluid_count, 3))
    for i in range(fluid_count):
        j = np.arange(fluid_count)
        r = x[j] - x[i]
        jump = fields[j] - fields[i] - 0.5 * np.einsum("jfa,ja->jf", grads[i][None] + grads[j], r)
        weight = np.abs(gradient_weights[i, j] @ v[i])
        out[i] = theta * weight @ jump
    return out[:, 2], out[:, :2]


def connected_air_surface(x, spacing, h, fluid_count, full, surface):
    """The candidates of ``surface`` with a short support (not ``full``) or air within (AIR_REACH + AIR_MARGIN)·dx,
    air by brute-force node distances and a flood fill by repeated 4-neighbour dilation (physics'
    connected_air_surface grid)."""
    from .physics import AIR_MARGIN, AIR_NODES_PER_SPACING, AIR_REACH

    cell, reach = spacing / AIR_NODES_PER_SPACING, AIR_REACH * spacing
    m = int(np.ceil(SUPPORT * h / cell))
    pad = reach + (2 * m + 2) * cell
    lo = x[:fluid_count].min(axis=0) - pad
    shape = np.ceil((x[:fluid_count].max(axis=0) + pad - lo) / cell).astype(int) + 1
    nodes = lo + cell * np.stack(np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij"), axis=-1)
    dry = np.ones(tuple(shape), dtype=bool)
    for xi in x:
        dry &= np.sum((nodes - xi) ** 2, axis=-1) >= reach**2
    air = np.zeros_like(dry)
    air[0, :] = air[-1, :] = air[:, 0] = air[:, -1] = True
    if min(shape) >= 2 * m + 1:
        windows = np.lib.stride_tricks.sliding_window_view(dry, (2 * m + 1, 2 * m + 1)).all(axis=(2, 3))
        air[m: shape[0] - m, m: shape[1] - m] |= windows
    air &= dry
    while True:
        grown = air.copy()
        grown[1:, :] |= air[:-1, :]
        grown[:-1, :] |= air[1:, :]
        grown[:, 1:] |= air[:, :-1]
        grown[:, :-1] |= air[:, 1:]
        grown &= dry
        if np.array_equal(grown, air):
            break
        air = grown
    air_nodes = nodes[air]
    out = np.asarray(surface, dtype=bool).copy()
    for i in np.flatnonzero(out[:fluid_count] & full):
        out[i] = np.any(np.sum((air_nodes - x[i]) ** 2, axis=1) <= ((AIR_REACH + AIR_MARGIN) * spacing) ** 2)
    return out


def bulk_viscosity(x, v, volume, h, kinematic_bulk_viscosity, fluid_count, method="fpm", kernel="cubic_spline"):
    """Dense (ζ/ρ) ∇(∇·v) at the fluid particles: ∇·v by the dense gradients, then its dense gradient at each i
    with the walls' divergence set to particle i's (no wall term)."""
    grad_v = approximate(x, volume, v, h, method, kernel)[1]  # [j, component, direction]
    div = grad_v[:, 0, 0] + grad_v[:, 1, 1]
    out = np.zeros((fluid_count, 2))
    for i in range(fluid_count):
        seen = div.copy()
        seen[fluid_count:] = div[i]
        out[i] = kinematic_bulk_viscosity * approximate(x, volume, seen, h, method, kernel)[1][i]
    return out


def transport_velocity(x, v, rho, shift, volume, h, background_pressure, fluid_count, method="fpm",
                       kernel="cubic_spline", periodic=None):
    """Dense Adami et al. (2013) terms: (acc, Δ∂ρ/∂t, Δ∂v/∂t) of the fluid particles.

    acc_i = (p_b/ρ_i) ∂∇f_i/∂f_i (= −(p_b/ρ_i) Σ_j g_ij), the dense gradient of f = 1 at i only;
    Δ∂ρ/∂t = −ρ ∇·s, Δ∂v^a/∂t = Σ_b ∂_b(ρ v^a s^b)/ρ, with s = ṽ − v (``shift``, fluid rows; 0 at the walls).
    """
    n = x.shape[0]
    s = np.zeros((n, 2))
    s[:fluid_count] = shift
    acc = np.zeros((fluid_count, 2))
    for i in range(fluid_count):
        unit = np.zeros(n)
        unit[i] = 1.0
        acc[i] = background_pressure / rho[i] * approximate(x, volume, unit, h, method, kernel, periodic)[1][i]
    stress = rho[:, None, None] * v[:, :, None] * s[:, None, :]  # A[j, a, b]
    grad_s = approximate(x, volume, s, h, method, kernel, periodic)[1]  # [j, b, direction]
    grad_a = approximate(x, volume, stress.reshape(n, 4), h, method, kernel, periodic)[1].reshape(n, 2, 2, 2)
    drho = -rho[:fluid_count] * np.einsum("jbb->j", grad_s[:fluid_count])
    dv = np.einsum("jabb->ja", grad_a[:fluid_count]) / rho[:fluid_count, None]
    return acc, drho, dv
