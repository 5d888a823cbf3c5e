"""The equations of Sections 3–5, one small function each (Numba, element-wise over particles).

Units: SI. ``grad_v[i, β, α]`` = ∂v^β/∂x^α at particle i (field index first, then direction).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .kernels import SUPPORT, _normalisation, _w_and_dw


@njit(cache=True, inline="always")
def _minimum_image(d, length):
    """A coordinate difference folded to the nearest periodic image (length 0: not periodic)."""
    if length > 0.0:
        return d - length * np.floor(d / length + 0.5)
    return d


@njit(cache=True, inline="always")
def _distance2(x, i, j, length):
    """|x_i − x_j|² with the minimum image on periodic axes."""
    r2 = 0.0
    for q in range(x.shape[1]):
        d = _minimum_image(x[i, q] - x[j, q], length[q])
        r2 += d * d
    return r2


@njit(cache=True)
def pressure_linear(rho, c):
    """Eq. 26: p = c² ρ (Pa)."""
    return c * c * rho


@njit(cache=True)
def pressure_tait(rho, rho0, c, gamma):
    """Eq. 25: p = B((ρ/ρ0)^γ − 1) with B = ρ0 c²/γ (Pa)."""
    b = rho0 * c * c / gamma
    whole = int(gamma)
    by_multiplication = whole == gamma  # γ = 7 for water: squarings cost a fifth of pow()
    out = np.empty_like(rho)
    for i in range(rho.shape[0]):
        ratio = rho[i] / rho0
        out[i] = b * ((ratio**whole if by_multiplication else ratio**gamma) - 1.0)
    return out


@njit(cache=True)
def tensile_clamp(p, p_min, count):
    """No tension: p_i = max(p_i, p(ρ0)) for the first ``count`` particles (Tait: p ≥ 0)."""
    for i in range(count):
        if p[i] < p_min:
            p[i] = p_min


def hydrostatic_pressure(depth, gravity, rho0, c, gamma, tait):
    """p − p(ρ0) at ``depth`` below the surface of a fluid at rest, dp/dd = ρ(p) g solved exactly.

    Tait (Eq. 25): B[(1 + (γ − 1) ρ0 g d / (γ B))^(γ/(γ−1)) − 1], B = ρ0 c²/γ; linear EOS (Eq. 26):
    c² ρ0 (exp(g d / c²) − 1). With ρ from this p and mass ρ ΔV the particles of a lattice are at
    rest: ∇p = ρ g holds at each of them (ρ0 g d instead leaves the column to sink by the
    compression, ½ ρ0 g H / (ρ0 c²) of the depth H).
    """
    depth = np.asarray(depth, dtype=np.float64)
    if not tait:
        return c * c * rho0 * np.expm1(gravity * depth / (c * c))
    b = rho0 * c * c / gamma
    if gamma == 1.0:
        return b * np.expm1(rho0 * gravity * depth / b)
    return b * ((1.0 + (gamma - 1.0) * rho0 * gravity * depth / (gamma * b)) ** (gamma / (gamma - 1.0)) - 1.0)


def sound_speed_estimate(density_variation, velocity_scale, length_scale, nu, force):
    """Eq. 28 (Morris et al. 1997): c = sqrt(max(V²/δ, νV/(δL), FL/δ)) in m/s."""
    d, v, length = density_variation, velocity_scale, length_scale
    return math.sqrt(max(v * v / d, nu * v / (d * length), force * length / d))


@njit(cache=True, inline="always")
def _continuity_at(i, rho, grad_v):
    """Eq. 20a at particle i: −ρ ∂v^β/∂x^β (``grad_v[i]`` rows from the first: ∇v^x, ∇v^y, …)."""
    div = 0.0
    for a in range(grad_v.shape[2]):
        div += grad_v[i, a, a]
    return -rho[i] * div


@njit(cache=True, parallel=True)
def continuity(rho, grad_v, fluid_count, out):
    """Eq. 20a: Dρ/Dt = −ρ ∂v^β/∂x^β, for the fluid particles (the first ``fluid_count``)."""
    for i in prange(fluid_count):
        out[i] = _continuity_at(i, rho, grad_v)


@njit(cache=True, parallel=True)
def convection(v, grad, fluid_count, drho, dv):
    """Eulerian frame (fixed particles, Section 2.1): ∂ρ/∂t = Dρ/Dt − v·∇ρ, ∂v/∂t = Dv/Dt − (v·∇)v.

    ``grad[i]`` rows: ∇v^x, ∇v^y, ∇p, ∇ρ.
    """
    dim = v.shape[1]
    for i in prange(fluid_count):
        for b in range(dim):
            drho[i] -= v[i, b] * grad[i, dim + 1, b]
        for a in range(dim):
            acc = 0.0
            for b in range(dim):
                acc += v[i, b] * grad[i, a, b]
            dv[i, a] -= acc


@njit(cache=True, parallel=True)
def upwind_dissipation(x, length, v, rho, grad, start, end, index, grad_weight, fluid_count, theta, drho, dv):
    """Eulerian frame: ∂f_i/∂t += θ Σ_j |v_i·g_ij| δf_ij for f = v^x, v^y, ρ, over fluid pairs (upwind bias).

    g_ij: the FPM gradient weights (∇f_i = Σ_j g_ij (f_j − f_i)). With δf_ij = f_j − f_i this is
    the dissipative half of first-order upwinding, (v·∇)f by the weights g_ij·v − |g_ij·v|; here
    δf_ij = f_j − f_i − ½(∇f_i + ∇f_j)·(x_j − x_i), the jump left after a linear reconstruction
    from both ends (MUSCL; the same jump as Antuono et al.'s 2010 δ-SPH): O(dx³) where f is
    smooth, so the term is a third-order upwind dissipation ~ |v| dx³ ∂⁴f that acts on the
    grid-scale modes a central difference leaves undamped. ``grad[i]`` rows: ∇v^x, ∇v^y, ∇p, ∇ρ.
    """
    dim = v.shape[1]
    for i in prange(fluid_count):
        acc_x = acc_y = acc_rho = 0.0
        for k in range(start[i], end[i]):
            j = index[k]
            if j >= fluid_count:  # no gradients at the walls
                continue
            rx = _minimum_image(x[j, 0] - x[i, 0], length[0])
            ry = _minimum_image(x[j, 1] - x[i, 1], length[1])
            weight = abs(grad_weight[k, 0] * v[i, 0] + grad_weight[k, 1] * v[i, 1])
            acc_x += weight * (v[j, 0] - v[i, 0] - 0.5 * ((grad[i, 0, 0] + grad[j, 0, 0]) * rx
                                                          + (grad[i, 0, 1] + grad[j, 0, 1]) * ry))
            acc_y += weight * (v[j, 1] - v[i, 1] - 0.5 * ((grad[i, 1, 0] + grad[j, 1, 0]) * rx
                                                          + (grad[i, 1, 1] + grad[j, 1, 1]) * ry))
            acc_rho += weight * (rho[j] - rho[i] - 0.5 * ((grad[i, dim + 1, 0] + grad[j, dim + 1, 0]) * rx
                                                          + (grad[i, dim + 1, 1] + grad[j, dim + 1, 1]) * ry))
        dv[i, 0] += theta * acc_x
        dv[i, 1] += theta * acc_y
        drho[i] += theta * acc_rho


@njit(cache=True, inline="always")
def _strain_rate_at(i, grad, dim, out):
    """Eqs. 19/21 at particle i from grad[i, β, α] = ∂v^β/∂x^α (the first dim rows of grad), into out[i]."""
    div = 0.0
    for a in range(dim):
        div += grad[i, a, a]
    k = 0
    for a in range(dim):
        for b in range(a, dim):
            e = grad[i, b, a] + grad[i, a, b]
            if a == b:
                e -= 2.0 / 3.0 * div
            out[i, k] = e
            k += 1


@njit(cache=True, parallel=True)
def strain_rate(grad_v, out):
    """Eqs. 19/21: ε^{αβ} = ∂v^β/∂x^α + ∂v^α/∂x^β − (2/3)(∇·v)δ^{αβ}, stored as the upper triangle.

    ``out[i]`` holds (ε^xx, ε^xy, ε^yy) in 2D, (ε^xx, ε^xy, ε^xz, ε^yy, ε^yz, ε^zz) in 3D.
    """
    for i in prange(grad_v.shape[0]):
        _strain_rate_at(i, grad_v, grad_v.shape[1], out)


@njit(cache=True, inline="always")
def _tri(a, b, dim):
    """Index of ε^{ab} in the upper-triangle storage of :func:`strain_rate`."""
    lo, hi = min(a, b), max(a, b)
    return lo * dim - lo * (lo - 1) // 2 + (hi - lo)


@njit(cache=True, inline="always")
def _momentum_at(i, rho, grad_p, grad_eps, mu, body_force, viscous, out):
    """Eq. 20b at particle i into out[i] (``viscous``: add the ∂ε/∂x term from grad_eps[i])."""
    dim = grad_p.shape[1]
    inv_rho = 1.0 / rho[i]
    for a in range(dim):
        acc = -grad_p[i, a] * inv_rho + body_force[a]
        if viscous:
            div = 0.0
            for b in range(dim):
                div += grad_eps[i, _tri(a, b, dim), b]
            acc += mu * inv_rho * div
        out[i, a] = acc


@njit(cache=True, inline="always")
def _strain_divergence_2d(i, eps, start, end, active, grad_weight):
    """∂ε^{αβ}/∂x^β of Eq. 20b at particle i (2D), ∇ε_i = Σ_j g_ij (ε_j − ε_i) over the active pairs.

    Each derivative is summed over the pairs in the same order as operators._gradient_at sums it (bit for bit
    what :func:`momentum` takes from that gradient), without storing ∇ε: (ε^xx,x + ε^xy,y, ε^xy,x + ε^yy,y).
    """
    xx, xy, yy = eps[i, 0], eps[i, 1], eps[i, 2]
    xx_x = xy_y = xy_x = yy_y = 0.0
    for k in range(start[i], end[i]):
        j = active[k]
        wx, wy = grad_weight[k, 0], grad_weight[k, 1]
        xx_x += (eps[j, 0] - xx) * wx
        d_xy = eps[j, 1] - xy
        xy_x += d_xy * wx
        xy_y += d_xy * wy
        yy_y += (eps[j, 2] - yy) * wy
    return 0.0 + xx_x + xy_y, 0.0 + xy_x + yy_y


@njit(cache=True, parallel=True)
def momentum(rho, grad_p, grad_eps, mu, body_force, fluid_count, out):
    """Eq. 20b: Dv^α/Dt = −(1/ρ) ∂p/∂x^α + (μ/ρ) ∂ε^{αβ}/∂x^β + F^α (body force per unit mass).

    ``grad_eps`` has zero rows when the scene is inviscid (no viscous pass was made).
    """
    viscous = mu > 0.0 and grad_eps.shape[0] > 0
    for i in prange(fluid_count):
        _momentum_at(i, rho, grad_p, grad_eps, mu, body_force, viscous, out)


@njit(cache=True, inline="always")
def _dw_over_r(r2, kernel, dim, a, inv_h):
    """W'(r)/r at r² = r2 with a = _normalisation(kernel, dim, h_i): ∇_i W_ij = (x_i − x_j) W'/r; 0 at r = 0."""
    if r2 == 0.0:
        return 0.0
    r = math.sqrt(r2)
    return _w_and_dw(kernel, dim, r * inv_h, a, inv_h)[1] / r


@njit(cache=True, inline="always")
def _sph_pressure_pair(rho_i, rho_j, vol_j, p_rho2_i, p_j, dw_r):
    """Monaghan (1994) pair factor: ∇p_i += f (x_i − x_j), f = ρ_i ρ_j ΔV_j (p_i/ρ_i² + p_j/ρ_j²) W'/r (p_rho2_i = p_i/ρ_i²)."""
    return rho_i * rho_j * vol_j * (p_rho2_i + p_j / (rho_j * rho_j)) * dw_r


@njit(cache=True, parallel=True)
def sph_symmetric_pressure_gradient(x, length, start, end, index, p, rho, volume, h, kernel, fluid_count, out):
    """Monaghan (1994): ∇p_i/ρ_i = Σ_j m_j (p_i/ρ_i² + p_j/ρ_j²) ∇_i W_ij, written as ∇p_i into ``out``."""
    dim = x.shape[1]
    for i in prange(fluid_count):
        a = _normalisation(kernel, dim, h[i])
        inv_h = 1.0 / h[i]
        p_rho2 = p[i] / (rho[i] * rho[i])
        for q in range(dim):
            out[i, q] = 0.0
        for k in range(start[i], end[i]):
            j = index[k]
            dw_r = _dw_over_r(_distance2(x, i, j, length), kernel, dim, a, inv_h)
            f = _sph_pressure_pair(rho[i], rho[j], volume[j], p_rho2, p[j], dw_r)
            for q in range(dim):
                out[i, q] += f * _minimum_image(x[i, q] - x[j, q], length[q])


@njit(cache=True, inline="always")
def _kernel_continuity_pair(rho_i, vol_j, vx, dw_r):
    """Eq. 20a in the SPH kernel form, pair share: Dρ_i/Dt += ρ_i ΔV_j (v_i − v_j)·(x_i − x_j) W'/r."""
    return rho_i * vol_j * vx * dw_r


@njit(cache=True, parallel=True)
def kernel_continuity(x, length, start, end, index, v, rho, volume, h, kernel, fluid_count, out):
    """Eq. 20a with ∇·v in the kernel form: Dρ_i/Dt = ρ_i Σ_j (v_i − v_j)·∇_i W_ij ΔV_j over every neighbour j
    (walls with their velocity), written into ``out``: ρ_i times the rate of Σ_j W_ij ΔV_j at fixed volumes, so
    ρ rises where particles pack (SI; x (N, 2) m, v (N, 2) m/s, volume m², h m; pairs start/end/index)."""
    dim = x.shape[1]
    for i in prange(fluid_count):
        a = _normalisation(kernel, dim, h[i])
        inv_h = 1.0 / h[i]
        acc = 0.0
        for k in range(start[i], end[i]):
            j = index[k]
            vx = 0.0
            for q in range(dim):
                vx += (v[i, q] - v[j, q]) * _minimum_image(x[i, q] - x[j, q], length[q])
            dw_r = _dw_over_r(_distance2(x, i, j, length), kernel, dim, a, inv_h)
            acc += _kernel_continuity_pair(rho[i], volume[j], vx, dw_r)
        out[i] = acc


@njit(cache=True, inline="always")
def _repulsive_pair(r2, strength, cutoff, n1, n2):
    """Section 5.1 pair factor: f_i += D [(r0/r)^n1 − (r0/r)^n2] / r² (x_i − x_j), for 0 < r < r0 (else 0)."""
    if r2 >= cutoff * cutoff or r2 == 0.0:
        return 0.0
    q = cutoff / math.sqrt(r2)
    return strength * (q**n1 - q**n2) / r2


@njit(cache=True)
def repulsive_force(x, length, start, index, fluid_count, strength, cutoff, n1, n2, out):
    """Section 5.1: the wall force per unit mass on each fluid particle, Σ over its wall neighbours j ≥ fluid_count."""
    for i in range(fluid_count):
        fx = fy = 0.0
        for k in range(start[i], start[i + 1]):
            j = index[k]
            if j < fluid_count:
                continue
            dx = _minimum_image(x[i, 0] - x[j, 0], length[0])
            dy = _minimum_image(x[i, 1] - x[j, 1], length[1])
            f = _repulsive_pair(dx * dx + dy * dy, strength, cutoff, n1, n2)
            fx += f * dx
            fy += f * dy
        out[i, 0], out[i, 1] = fx, fy


@njit(cache=True)  # serial: the wall rows are a thin boundary, and a parallel kernel costs ~1.5 s to compile
def wall_pressure(x, length, start, index, weight, fluid_count, p, rho, body_force, p_empty):
    """Wall pressure extrapolated from the fluid (Adami, Hu & Adams 2012), hydrostatics included.

    p_w = Σ_f (p_f + ρ_f F·(x_w − x_f)) W_wf ΔV_f / Σ_f W_wf ΔV_f; ``p_empty`` where no fluid is near.
    Written into p[fluid_count:]. The paper does not say how wall pressure is set; this keeps
    the wall in hydrostatic balance under gravity, which a fixed wall density does not.
    """
    n, dim = x.shape
    for w in range(fluid_count, n):
        num = 0.0
        den = 0.0
        for k in range(start[w], start[w + 1]):
            j = index[k]
            if j >= fluid_count:
                continue
            hydro = 0.0
            for a in range(dim):
                d = _minimum_image(x[w, a] - x[j, a], length[a])
                hydro += body_force[a] * d
            wk = weight[k]
            num += (p[j] + rho[j] * hydro) * wk
            den += wk
        p[w] = num / den if den > 0.0 else p_empty


@njit(cache=True, parallel=True)
def wall_velocity(start, index, weight, fluid_count, prescribed, tangent, free_slip, extrapolated, v):
    """Wall velocities from the fluid's, ṽ_w = Σ_f v_f W_wf ΔV_f / Σ_f W_wf ΔV_f (extrapolated as in wall_pressure).

    Free slip: v_w = v_prescribed + ((ṽ_w − v_prescribed)·t) t, the fluid's tangential velocity with
    the prescribed normal one (no shear at the wall). Extrapolated no slip (Adami, Hu & Adams 2012,
    Eqs. 22-23): v_w = 2 v_prescribed − ṽ_w, the fluid's profile continued through the wall line, for
    rows outside it. Rows without fluid nearby, and plain no-slip rows, keep the prescribed velocity.
    Written into v[fluid_count:].
    """
    n, dim = v.shape
    for w in prange(fluid_count, n):
        row = w - fluid_count
        for a in range(dim):
            v[w, a] = prescribed[row, a]
        if not (free_slip[row] or extrapolated[row]):
            continue
        den = along = mean_x = mean_y = 0.0
        for k in range(start[w], start[w + 1]):
            j = index[k]
            if j >= fluid_count:
                continue
            wk = weight[k]
            for a in range(dim):
                along += (v[j, a] - prescribed[row, a]) * tangent[row, a] * wk
            mean_x += v[j, 0] * wk
            mean_y += v[j, 1] * wk
            den += wk
        if den == 0.0:
            continue
        if extrapolated[row]:
            v[w, 0] = 2.0 * prescribed[row, 0] - mean_x / den
            v[w, 1] = 2.0 * prescribed[row, 1] - mean_y / den
        else:
            for a in range(dim):
                v[w, a] += along / den * tangent[row, a]


@njit(cache=True, inline="always")
def _density_diffusion_pair(jump, vol_j, dw_r):
    """δ-SPH pair term ψ x_ji·∇_i W_ij / r² ΔV_j = −ψ W'/r ΔV_j, ψ = 2·jump (Molteni & Colagrossi 2009)."""
    return -2.0 * jump * dw_r * vol_j


@njit(cache=True, inline="always")
def _hydrostatic_slope(rho_i, rho0, c, gamma):
    """ρ_i dρ/dp at ρ_i: ρ_i / c_i², c_i² = c0² (ρ_i/ρ0)^(γ−1) (Tait; γ = 1 for the linear EOS).

    Fourtakas et al. (2019): ρ_j^H − ρ_i^H = slope · F·(x_j − x_i), the hydrostatic density
    difference. They take ρ0 for ρ_i; with ρ_i the state the diffusion leaves alone is the one
    at rest under Eq. 20b (∇p = ρ F), not ∇p = ρ0 F (which differs by the compression, ~0.5 %).
    """
    return rho_i / (c * c) * (rho_i / rho0) ** (1.0 - gamma)


@njit(cache=True, inline="always")
def _kernel_gradient_sum(i, x, length, start, index, volume, h, kernel):
    """Σ_j ∇_i W_ij ΔV_j over i's listed neighbours (walls included): minus it, normalised, is the outward surface normal."""
    a = _normalisation(kernel, 2, h[i])
    inv_h = 1.0 / h[i]
    gx = 0.0
    gy = 0.0
    for k in range(start[i], start[i + 1]):
        j = index[k]
        dx = _minimum_image(x[i, 0] - x[j, 0], length[0])
        dy = _minimum_image(x[i, 1] - x[j, 1], length[1])
        r = math.sqrt(dx * dx + dy * dy)
        if r == 0.0 or r >= SUPPORT * h[i]:
            continue
        dw = _w_and_dw(kernel, 2, r * inv_h, a, inv_h)[1]
        gx += dw * dx / r * volume[j]
        gy += dw * dy / r * volume[j]
    return gx, gy


@njit(cache=True, parallel=True)
def surface_pressure(x, length, start, index, volume, h, kernel, surface, body_force, rho0, p_ref, fluid_count, p):
    """The dynamic condition p = p(ρ0) where the surface is, half a spacing out along the normal.

    p_i = p(ρ0) + ρ0 max(0, −F·n_i) √ΔV_i / 2, n_i = −Σ_j ∇_i W_ij ΔV_j / |·| (outward, walls
    included): the hydrostatic pressure of the layer between a surface particle and the surface.
    Facing down (F·n > 0) p_i = p(ρ0). Written into p[i] of the surface particles.
    """
    for i in prange(fluid_count):
        if not surface[i]:
            continue
        gx, gy = _kernel_gradient_sum(i, x, length, start, index, volume, h, kernel)
        norm = math.sqrt(gx * gx + gy * gy)
        down = 0.0 if norm == 0.0 else (body_force[0] * gx + body_force[1] * gy) / norm  # −F·n
        p[i] = p_ref + rho0 * max(0.0, down) * 0.5 * math.sqrt(volume[i])


@njit(cache=True, inline="always")
def _artificial_viscosity_pair(vx, r2, rho_i, rho_j, vol_j, h_i, c, alpha, dw_r):
    """Monaghan (1992) pair factor of an approaching pair (v_ij·x_ij = vx < 0): Dv_i/Dt −= m_j Π_ij W'/r (x_i − x_j)."""
    pi_ij = -alpha * c * h_i * vx / (0.5 * (rho_i + rho_j) * (r2 + 0.01 * h_i * h_i))
    return rho_j * vol_j * pi_ij * dw_r


@njit(cache=True, parallel=True)
def shepard_density(start, index, weight, rho, self_weight, fluid_count, out):
    """Density re-initialisation: ρ_i = Σ_j ρ_j W_ij ΔV_j / Σ_j W_ij ΔV_j over fluid j, self included."""
    for i in prange(fluid_count):
        num = rho[i] * self_weight[i]
        den = self_weight[i]
        for k in range(start[i], start[i + 1]):
            j = index[k]
            if j < fluid_count:
                num += rho[j] * weight[k]
                den += weight[k]
        out[i] = num / den


@njit(cache=True, parallel=True)
def direct_viscous(rho, v, start, end, index, laplacian_weight, mu, fluid_count, out):
    """Dv_i/Dt += (μ/ρ_i) ∇²v_i with the direct quadratic-fit Laplacian (the blended part of the viscous term)."""
    dim = v.shape[1]
    for i in prange(fluid_count):
        for a in range(dim):
            acc = 0.0
            for k in range(start[i], end[i]):
                acc += laplacian_weight[k] * (v[index[k], a] - v[i, a])
            out[i, a] += mu / rho[i] * acc


@njit(cache=True, parallel=True)
def particle_shift(x, v, length, start, index, volume, h, kernel, spacing, strength, dt, movable, tangential,
                   fluid_count, out):
    """Lind et al. (2012) shifting, δr_i = −A h |v_i| dt Σ_j (1 + 0.2 (W_ij/W(Δx))⁴) ∇_i W_ij ΔV_j (Skillen 2013).

    Only particles flagged ``movable`` are shifted (the others get δr = 0): near a free
    surface the concentration gradient points out of the fluid and would spread the surface.
    Those flagged ``tangential`` (at the surface) keep only the part of δr normal to
    n = Σ_j ∇_i W_ij ΔV_j (Lind et al. 2012: along the surface).
    """
    dim = x.shape[1]
    for i in prange(fluid_count):
        for q in range(dim):
            out[i, q] = 0.0
        if not movable[i]:
            continue
        a = _normalisation(kernel, dim, h[i])
        inv_h = 1.0 / h[i]
        w_ref = _w_and_dw(kernel, dim, spacing * inv_h, a, inv_h)[0]
        speed = 0.0
        for q in range(dim):
            speed += v[i, q] * v[i, q]
        coeff = strength * h[i] * math.sqrt(speed) * dt
        nx = ny = 0.0  # Σ_j ∇_i W_ij ΔV_j (2D), the surface normal of a tangential particle
        for k in range(start[i], start[i + 1]):
            j = index[k]
            r2 = _distance2(x, i, j, length)
            if r2 == 0.0:
                continue
            r = math.sqrt(r2)
            w, dw = _w_and_dw(kernel, dim, r * inv_h, a, inv_h)
            scale = (1.0 + 0.2 * (w / w_ref) ** 4) * dw / r * volume[j]
            for q in range(dim):
                out[i, q] -= coeff * scale * _minimum_image(x[i, q] - x[j, q], length[q])
            if tangential[i]:
                nx += dw / r * volume[j] * _minimum_image(x[i, 0] - x[j, 0], length[0])
                ny += dw / r * volume[j] * _minimum_image(x[i, 1] - x[j, 1], length[1])
        n2 = nx * nx + ny * ny
        if tangential[i] and n2 > 0.0:
            along = (out[i, 0] * nx + out[i, 1] * ny) / n2
            out[i, 0] -= along * nx
            out[i, 1] -= along * ny


@njit(cache=True, parallel=True)
def free_surface_scan(x, length, start, index, volume, h, kernel, certain, fluid_count, surface):
    """Marrone et al. (2010) second step: a candidate stays on the surface only if its umbrella is empty.

    n_i = −Σ_j ∇_i W_ij ΔV_j / |·| (outward), x_T = x_i + h n_i. Any neighbour j (wall included) with
    |x_ji| ≥ √2 h and |x_j − x_T| < h, or |x_ji| < √2 h and |n·(x_j − x_T)| + |τ·(x_j − x_T)| < h,
    clears the flag. Candidates with coverage below ``certain`` (0.2 in the paper) are kept as they are.
    """
    for i in prange(fluid_count):
        if not surface[i] or certain[i]:
            continue
        gx, gy = _kernel_gradient_sum(i, x, length, start, index, volume, h, kernel)
        norm = math.sqrt(gx * gx + gy * gy)
        if norm == 0.0:
            continue
        nx, ny = -gx / norm, -gy / norm
        hi = h[i]
        tx, ty = x[i, 0] + hi * nx, x[i, 1] + hi * ny
        for k in range(start[i], start[i + 1]):
            j = index[k]
            rx = _minimum_image(x[j, 0] - x[i, 0], length[0])
            ry = _minimum_image(x[j, 1] - x[i, 1], length[1])
            ex, ey = x[i, 0] + rx - tx, x[i, 1] + ry - ty
            if rx * rx + ry * ry >= 2.0 * hi * hi:
                inside = ex * ex + ey * ey < hi * hi
            else:
                inside = abs(nx * ex + ny * ey) + abs(-ny * ex + nx * ey) < hi
            if inside:
                surface[i] = False
                break


AIR_NODES_PER_SPACING = 2
"""Air grid nodes per particle spacing dx (node distance dx/2)."""
AIR_REACH = 1.0
"""A grid node is air when no particle (wall included) lies within AIR_REACH·dx of it."""
AIR_MARGIN = 0.5
"""A candidate stays on the surface when outside air lies within (AIR_REACH + AIR_MARGIN)·dx of it."""
FULL_SUPPORT = 0.95
"""Σ_j W_ij ΔV_j⁰ (self and walls included) from which a support counts as full (≈ 1 on a lattice)."""


def connected_air_surface(x, spacing, h, fluid_count, full, surface):
    """Clear the free-surface flag of candidates with a full support that are not next to outside air.

    x (N, 2) m: every particle, walls included; spacing: the particle spacing dx, m; h: the
    largest smoothing length, m; full (fluid_count,) bool: the support is full (the caller's
    measure, Σ_j W_ij ΔV_j⁰ ≥ FULL_SUPPORT); surface (fluid_count,) bool, the candidates, cleared
    in place. Air: the points farther than AIR_REACH·dx from every particle, on a grid of dx/2
    over the fluid's bounding box widened by dx + 4h, reached by a 4-connected flood fill from
    the grid's border or from a void wider than the kernel support (a square 4h across). A
    candidate with a full support and no such air within (AIR_REACH + AIR_MARGIN)·dx is inside
    the bulk (a clumped patch whose moment matrix is anisotropic); one beside an enclosed void
    keeps its flag only if the void leaves its support short (a stretched layer opening up).
    Not for periodic axes.
    """
    cell = spacing / AIR_NODES_PER_SPACING
    reach = AIR_REACH * spacing
    void_half_width = int(math.ceil(SUPPORT * h / cell))
    pad = reach + 2.0 * void_half_width * cell + 2.0 * cell  # room for a void square beside the fluid
    fluid = x[:fluid_count]
    lo = fluid.min(axis=0) - pad
    shape = np.ceil((fluid.max(axis=0) + pad - lo) / cell).astype(np.int64) + 1
    wet = _wet_nodes(x, lo, cell, reach, shape[0], shape[1])
    air = _connected_air(wet, void_half_width)
    _clear_far_from_air(x, lo, cell, air, reach + AIR_MARGIN * spacing, fluid_count, full, surface)


@njit(cache=True)
def _wet_nodes(x, lo, cell, reach, nx, ny):
    """Grid nodes lo + (a, b)·cell closer than ``reach`` to some particle."""
    wet = np.zeros((nx, ny), dtype=np.bool_)
    r2 = reach * reach
    span = reach / cell
    for i in range(x.shape[0]):
        ua, ub = (x[i, 0] - lo[0]) / cell, (x[i, 1] - lo[1]) / cell
        for a in range(max(0, int(math.ceil(ua - span))), min(nx, int(math.floor(ua + span)) + 1)):
            for b in range(max(0, int(math.ceil(ub - span))), min(ny, int(math.floor(ub + span)) + 1)):
                dx, dy = (a - ua) * cell, (b - ub) * cell
                if dx * dx + dy * dy < r2:
                    wet[a, b] = True
    return wet


@njit(cache=True)
def _connected_air(wet, void_half_width):
    """Dry nodes 4-connected to the grid's border or to a dry square of (2·void_half_width + 1)² nodes."""
    nx, ny = wet.shape
    m = void_half_width
    count = np.zeros((nx + 1, ny + 1), dtype=np.int64)  # summed-area table of wet nodes
    for a in range(nx):
        for b in range(ny):
            count[a + 1, b + 1] = count[a, b + 1] + count[a + 1, b] - count[a, b] + wet[a, b]
    air = np.zeros((nx, ny), dtype=np.bool_)
    stack = np.empty(nx * ny, dtype=np.int64)
    top = 0
    for a in range(nx):
        for b in range(ny):
            if wet[a, b]:
                continue
            border = a == 0 or b == 0 or a == nx - 1 or b == ny - 1
            a0, a1, b0, b1 = max(0, a - m), min(nx, a + m + 1), max(0, b - m), min(ny, b + m + 1)
            void = a1 - a0 == 2 * m + 1 and b1 - b0 == 2 * m + 1 and \
                count[a1, b1] - count[a0, b1] - count[a1, b0] + count[a0, b0] == 0
            if border or void:
                air[a, b] = True
                stack[top] = a * ny + b
                top += 1
    while top > 0:
        top -= 1
        a, b = stack[top] // ny, stack[top] % ny
        for da, db in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            p, q = a + da, b + db
            if 0 <= p < nx and 0 <= q < ny and not wet[p, q] and not air[p, q]:
                air[p, q] = True
                stack[top] = p * ny + q
                top += 1
    return air


@njit(cache=True, parallel=True)
def _clear_far_from_air(x, lo, cell, air, distance, fluid_count, full, surface):
    """surface[i] = False where particle i's support is full and no air node lies within ``distance`` of it."""
    nx, ny = air.shape
    d2 = distance * distance
    span = distance / cell
    for i in prange(fluid_count):
        if not surface[i] or not full[i]:
            continue
        ua, ub = (x[i, 0] - lo[0]) / cell, (x[i, 1] - lo[1]) / cell
        near = False
        for a in range(max(0, int(math.ceil(ua - span))), min(nx, int(math.floor(ua + span)) + 1)):
            for b in range(max(0, int(math.ceil(ub - span))), min(ny, int(math.floor(ub + span)) + 1)):
                dx, dy = (a - ua) * cell, (b - ub) * cell
                if air[a, b] and dx * dx + dy * dy <= d2:
                    near = True
                    break
            if near:
                break
        surface[i] = near


@njit(cache=True, parallel=True)
def number_density(x, length, start, index, volume0, h, kernel, surface, fluid_count, out):
    """Σ_j W_ij ΔV_j⁰ over all particles, self included, with the start volumes ΔV⁰ (≈ 1 on a lattice).

    Rises where particles clump (a packing measure independent of ρ); NaN at a particle on the
    free surface or with a surface particle inside its support (not interior).
    """
    for i in prange(fluid_count):
        a = _normalisation(kernel, 2, h[i])
        inv_h = 1.0 / h[i]
        acc = _w_and_dw(kernel, 2, 0.0, a, inv_h)[0] * volume0[i]
        interior = not surface[i]
        for k in range(start[i], start[i + 1]):
            j = index[k]
            r2 = _distance2(x, i, j, length)
            if r2 >= (SUPPORT * h[i]) ** 2:
                continue
            if j < fluid_count and surface[j]:
                interior = False
            acc += _w_and_dw(kernel, 2, math.sqrt(r2) * inv_h, a, inv_h)[0] * volume0[j]
        out[i] = acc if interior else np.nan


def summation_density(start_density, support, out=None):
    """ρ_i = (m_i/ΔV_i⁰) Σ_j W_ij ΔV_j⁰ from ``support`` = Σ_j W_ij ΔV_j⁰ (number_density): Adami et al. 2013's
    m_i Σ_j W_ij (kg/m³ from m_i/ΔV_i⁰ in kg/m³ and the dimensionless sum)."""
    return np.multiply(start_density, support, out=out)


@njit(cache=True, inline="always")
def _self_coupling_factor(p_i, rho_i, p_hat_sum, w_sum):
    """2 (p_i − p̂_i)/ρ_i, p̂_i = p_hat_sum/w_sum: Dv_i/Dt −= it × G_i, G_i = Σ_j g_ij, the difference-form ∇p's
    self-coupling reversed (spec.stabilisers.stable_self_coupling; summed in passes._pair_pass).

    With ∇f_i = Σ_j g_ij (f_j − f_i) in both Eq. 20a and 20b, a particle's own pressure pushes it
    along G_i/ρ_i and that motion compresses it by ρ G_i·δv: δρ̈ = c² |G_i|² δρ grows at rate c|G_i|
    wherever its support is lopsided (G_i ≠ 0). This term turns ∂∇p_i/∂p_i from −G_i into +G_i
    (δρ̈ = −c²|G_i|² δρ: an oscillation). p̂_i = Σ_j W_ij ΔV_j (p_j + ∇p_j·x_ij) / Σ_j W_ij ΔV_j over
    fluid j ≠ i, the pressure at i from its neighbours: equal to p_i for a linear p (no change to a
    hydrostatic or uniform field). Not applied on the free surface (p set there).
    """
    return 2.0 * (p_i - p_hat_sum / w_sum) / rho_i


@njit(cache=True, inline="always")
def _background_acceleration(rho_i, background_pressure, g_sum):
    """Adami, Hu & Adams (2013) Eq. 13: −(p_b/ρ_i) ∇1 in the sum form Σ_j g_ij (zero on a uniform lattice)."""
    return -background_pressure / rho_i * g_sum


@njit(cache=True, parallel=True)
def bulk_viscosity(start, end, active, grad_weight, grad, kinematic_bulk_viscosity, fluid_count, dv):
    """Dv_i/Dt += (ζ/ρ) ∇(∇·v)_i, the bulk-viscous term of the compressible Navier–Stokes equations (Stokes 1845)
    with the gradient weights: Σ_j g_ij (D_j − D_i) over fluid neighbours j, D = ∂u/∂x + ∂v/∂y from the gradients
    pass (``grad`` [particle, v component, direction]); the walls carry D_i (no wall term)."""
    for i in prange(fluid_count):
        div_i = grad[i, 0, 0] + grad[i, 1, 1]
        gx = gy = 0.0
        for k in range(start[i], end[i]):
            j = active[k]
            if j >= fluid_count:
                continue
            jump = grad[j, 0, 0] + grad[j, 1, 1] - div_i
            gx += grad_weight[k, 0] * jump
            gy += grad_weight[k, 1] * jump
        dv[i, 0] += kinematic_bulk_viscosity * gx
        dv[i, 1] += kinematic_bulk_viscosity * gy


@njit(cache=True, inline="always")
def _artificial_stress(rho, v, shift, j, a, b, fluid_count):
    """Adami et al. (2013) Eq. 8's A^ab = ρ v^a (ṽ − v)^b at particle j (0 at the walls: they move with v)."""
    if j >= fluid_count:
        return 0.0
    return rho[j] * v[j, a] * shift[j, b]


@njit(cache=True, parallel=True)
def transport_velocity(start, end, active, grad_weight, rho, v, shift, background_pressure, fluid_count, acc, drho,
                       dv):
    """The transport-velocity formulation of Adami, Hu & Adams (2013) with the gradient weights g_ij (Eq. 10/15/14).

    Particles are carried by ṽ = v + shift; ``shift`` = ṽ − v of the last drift (fluid rows).
    acc_i: the background-pressure acceleration of Eq. 13, −(p_b/ρ_i) Σ_j g_ij (that step's ṽ − v is
    ½ dt acc, the leapfrog's half kick). Dv_i/Dt += (1/ρ_i) ∇·A_i, A = ρ v ⊗ (ṽ − v) (Eq. 8's artificial
    stress: the momentum a particle carried at ṽ instead of v takes along); Dρ_i/Dt −= ρ_i ∇·(ṽ − v)_i
    (the mass carried at ṽ, as Adami's summation density does) if drho has rows (none: the summation density
    replaces Dρ/Dt). Divergences by Σ_j g_ij·(f_j − f_i).
    """
    continuity = drho.shape[0] > 0
    for i in prange(fluid_count):
        gx = gy = div_shift = div_ax = div_ay = 0.0
        for k in range(start[i], end[i]):
            j = active[k]
            wx, wy = grad_weight[k, 0], grad_weight[k, 1]
            gx += wx
            gy += wy
            sx = shift[j, 0] if j < fluid_count else 0.0
            sy = shift[j, 1] if j < fluid_count else 0.0
            div_shift += (sx - shift[i, 0]) * wx + (sy - shift[i, 1]) * wy
            div_ax += ((_artificial_stress(rho, v, shift, j, 0, 0, fluid_count)
                        - _artificial_stress(rho, v, shift, i, 0, 0, fluid_count)) * wx
                       + (_artificial_stress(rho, v, shift, j, 0, 1, fluid_count)
                          - _artificial_stress(rho, v, shift, i, 0, 1, fluid_count)) * wy)
            div_ay += ((_artificial_stress(rho, v, shift, j, 1, 0, fluid_count)
                        - _artificial_stress(rho, v, shift, i, 1, 0, fluid_count)) * wx
                       + (_artificial_stress(rho, v, shift, j, 1, 1, fluid_count)
                          - _artificial_stress(rho, v, shift, i, 1, 1, fluid_count)) * wy)
        acc[i, 0] = _background_acceleration(rho[i], background_pressure, gx)
        acc[i, 1] = _background_acceleration(rho[i], background_pressure, gy)
        if continuity:
            drho[i] -= rho[i] * div_shift
        dv[i, 0] += div_ax / rho[i]
        dv[i, 1] += div_ay / rho[i]
