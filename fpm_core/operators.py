"""SPH, CSPM and FPM particle approximations of a field and its gradient (Section 2).

Every method is written as one local linear map per particle i,

    F_i = C_i · B'_i + f_i · o_i,   B'_i = Σ_j (f_j − f_i) φ_ij ΔV_j,

with F_i = [value, ∂f/∂x^1 .. ∂f/∂x^d] and basis φ_ij = [W_ij, ∇_i W_ij]. C_i and o_i depend
only on positions and volumes, so they are built once and applied to any number of fields:

- FPM (Eq. 10): C = A⁻¹, o = e_0, A_Mk = Σ_j φ_M [1, x_j − x_i]_k ΔV_j (self term included).
- CSPM (Eqs. 12 and 15): value by Shepard normalisation, gradient by the corrected matrix
  Σ_j (x_j − x_i)^α ∇^β W_ij ΔV_j; the particle's own f_i is used in Eq. 15 (Chen & Beraun).
- SPH (Eqs. 13–14): C = I, o = Σ_j φ_ij ΔV_j (the plain summations).

Singular or ill-conditioned local matrices (isolated particles, a line of neighbours, a
one-sided free surface): the 1-norm condition number of the scaled matrix (gradient
unknowns in units of h) is compared with ``max_condition``; above it FPM falls back to
CSPM for that particle, and CSPM to a Shepard value with the SPH difference gradient
Σ_j (f_j − f_i) ∇_i W_ij ΔV_j — always finite (an isolated particle keeps its own value and
gets a zero gradient). ``status`` records which level each particle used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .kernels import SUPPORT, _normalisation, _w_and_dw, kernel_id
from .neighbours import Box, Neighbours, check_points, find_neighbours
from .parallel import chunk_bounds, chunk_count

METHODS = {"sph": 0, "cspm": 1, "fpm": 2}
AS_REQUESTED, CSPM_FALLBACK, SHEPARD_FALLBACK = 0, 1, 2
DEFAULT_MAX_CONDITION = 1e6


def method_id(method: str) -> int:
    try:
        return METHODS[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}; choose one of {sorted(METHODS)}") from None


@njit(cache=True)
def _invert(a, n, inv, work):
    """Gauss–Jordan inverse of the leading n×n block of ``a`` into ``inv``; returns 1-norm condition (inf if singular)."""
    norm = 0.0
    for c in range(n):
        s = 0.0
        for r in range(n):
            s += abs(a[r, c])
            work[r, c] = a[r, c]
            inv[r, c] = 1.0 if r == c else 0.0
        norm = max(norm, s)
    if norm == 0.0:
        return np.inf
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(work[r, c]) > abs(work[p, c]):
                p = r
        if abs(work[p, c]) <= 1e-14 * norm:
            return np.inf
        if p != c:
            for k in range(n):
                work[c, k], work[p, k] = work[p, k], work[c, k]
                inv[c, k], inv[p, k] = inv[p, k], inv[c, k]
        piv = 1.0 / work[c, c]
        for k in range(n):
            work[c, k] *= piv
            inv[c, k] *= piv
        for r in range(n):
            if r != c and work[r, c] != 0.0:
                fct = work[r, c]
                for k in range(n):
                    work[r, k] -= fct * work[c, k]
                    inv[r, k] -= fct * inv[c, k]
    inv_norm = 0.0
    for c in range(n):
        s = 0.0
        for r in range(n):
            s += abs(inv[r, c])
        inv_norm = max(inv_norm, s)
    return norm * inv_norm


@njit(cache=True, inline="always")
def _basis_and_moments(i, x, vol, h, length, start, index, kernel, phi, base, a, dx):
    """Fill phi[k − base] = [W, ∇_i W]·ΔV_j for i's neighbours k and the moment matrix a (Eq. 9)."""
    dim = x.shape[1]
    m = dim + 1
    for r in range(m):
        for c in range(m):
            a[r, c] = 0.0
    hi = h[i]
    inv_h = 1.0 / hi
    norm = _normalisation(kernel, dim, hi)
    a[0, 0] = _w_and_dw(kernel, dim, 0.0, norm, inv_h)[0] * vol[i]
    for k in range(start[i], start[i + 1]):
        j = index[k]
        r2 = 0.0
        for q in range(dim):
            d = x[j, q] - x[i, q]
            if length[q] > 0.0:
                d -= length[q] * np.floor(d * (1.0 / length[q]) + 0.5)
            dx[q] = d
            r2 += d * d
        r = np.sqrt(r2)
        w, dw = _w_and_dw(kernel, dim, r * inv_h, norm, inv_h)
        row = k - base
        phi[row, 0] = w * vol[j]
        gv = -dw * vol[j] / r if r > 0.0 else 0.0
        for q in range(dim):
            phi[row, 1 + q] = gv * dx[q]
        for mm in range(m):
            pm = phi[row, mm]
            a[mm, 0] += pm
            for q in range(dim):
                a[mm, 1 + q] += pm * dx[q]


@njit(cache=True)
def _factor(a, hi, method, max_cond, sph_difference, cmat, offset, s, inv, work):
    """C_i and o_i of one particle from its moment matrix a; returns (condition, status)."""
    m = a.shape[0]
    dim = m - 1
    for r in range(m):
        offset[r] = 0.0
        for c in range(m):
            cmat[r, c] = 0.0
    offset[0] = 1.0
    if method == 0:  # SPH, Eqs. 13-14
        for r in range(m):
            cmat[r, r] = 1.0
            if not sph_difference:
                offset[r] = a[r, 0]
        return 1.0, AS_REQUESTED
    if method == 2:  # FPM, Eq. 10, scaled so gradient unknowns are in units of h
        for r in range(m):
            for c in range(m):
                sr = hi if r > 0 else 1.0
                sc = 1.0 / hi if c > 0 else 1.0
                s[r, c] = a[r, c] * sr * sc
        cnd = _invert(s, m, inv, work)
        if cnd <= max_cond:
            for r in range(m):
                for c in range(m):
                    sr = 1.0 / hi if r > 0 else 1.0
                    sc = hi if c > 0 else 1.0
                    cmat[r, c] = sr * inv[r, c] * sc
            return cnd, AS_REQUESTED
    cmat[0, 0] = 1.0 / a[0, 0]  # Shepard value, Eq. 12 (a[0,0] > 0: self term)
    for r in range(dim):
        for c in range(dim):
            s[r, c] = a[1 + r, 1 + c]
    cnd = _invert(s, dim, inv, work)
    if cnd <= max_cond:  # CSPM gradient, Eq. 15
        for r in range(dim):
            for c in range(dim):
                cmat[1 + r, 1 + c] = inv[r, c]
        return cnd, (CSPM_FALLBACK if method == 2 else AS_REQUESTED)
    for r in range(dim):  # last resort: SPH difference gradient
        cmat[1 + r, 1 + r] = 1.0
    return 1.0, SHEPARD_FALLBACK


@njit(cache=True, parallel=True)
def _build_operators(x, vol, h, length, start, index, kernel, method, max_cond, sph_difference):
    n, dim = x.shape
    m = dim + 1
    phi = np.empty((index.shape[0], m))
    cmat = np.zeros((n, m, m))
    offset = np.zeros((n, m))
    cond = np.ones(n)
    status = np.zeros(n, dtype=np.int8)
    for ch in prange(chunk_count(n)):  # a thin shell (fpm_core/parallel.py)
        _build_operators_chunk(np.int64(ch), x, vol, h, length, start, index, kernel, method, max_cond, sph_difference,
                               phi, cmat, offset, cond, status)
    return phi, cmat, offset, cond, status


@njit(cache=True, error_model="numpy")
def _build_operators_chunk(ch, x, vol, h, length, start, index, kernel, method, max_cond, sph_difference, phi, cmat,
                           offset, cond, status):
    """_build_operators for the particles of chunk ch."""
    m = x.shape[1] + 1
    a, s, inv, work = np.empty((m, m)), np.empty((m, m)), np.empty((m, m)), np.empty((m, m))
    dx = np.empty(x.shape[1])
    lo, hi = chunk_bounds(ch, x.shape[0])
    for i in range(lo, hi):
        _basis_and_moments(i, x, vol, h, length, start, index, kernel, phi, 0, a, dx)
        cond[i], status[i] = _factor(a, h[i], method, max_cond, sph_difference, cmat[i], offset[i], s, inv, work)


@njit(cache=True, inline="always")
def _min_eigenvalue(a, dim):
    """Smallest eigenvalue of the symmetric part of a[1:, 1:] (exact in 1D/2D, min diagonal in 3D)."""
    if dim == 1:
        return a[1, 1]
    if dim == 2:
        p, q, r = a[1, 1], 0.5 * (a[1, 2] + a[2, 1]), a[2, 2]
        mean = 0.5 * (p + r)
        return mean - np.sqrt(0.25 * (p - r) ** 2 + q * q)
    return min(a[1, 1], a[2, 2], a[3, 3])


@njit(cache=True, inline="always")
def _offset_2d(x, i, j, lx, ly, inv_lx, inv_ly):
    """x_j − x_i with the minimum image (the folding of _basis_and_moments, bit for bit)."""
    dx = x[j, 0] - x[i, 0]
    dy = x[j, 1] - x[i, 1]
    if lx > 0.0:
        dx -= lx * np.floor(dx * inv_lx + 0.5)
    if ly > 0.0:
        dy -= ly * np.floor(dy * inv_ly + 0.5)
    return dx, dy


@njit(cache=True, inline="always")
def _fpm_gradient_rows_2d(a, hi, max_cond, cmat):
    """Rows 1-2 of C = A⁻¹ (Eq. 10) by the adjugate of the h-scaled 3×3 matrix; returns its 1-norm condition.

    The same scaling and condition as _factor's Gauss–Jordan path, equal to round-off;
    inf if singular, and cmat is left untouched when the condition exceeds max_cond.
    """
    inv_h = 1.0 / hi
    s00, s01, s02 = a[0, 0], a[0, 1] * inv_h, a[0, 2] * inv_h
    s10, s11, s12 = a[1, 0] * hi, a[1, 1] * hi * inv_h, a[1, 2] * hi * inv_h
    s20, s21, s22 = a[2, 0] * hi, a[2, 1] * hi * inv_h, a[2, 2] * hi * inv_h
    norm = max(abs(s00) + abs(s10) + abs(s20), abs(s01) + abs(s11) + abs(s21), abs(s02) + abs(s12) + abs(s22))
    m00, m01, m02 = s11 * s22 - s12 * s21, s02 * s21 - s01 * s22, s01 * s12 - s02 * s11
    m10, m11, m12 = s12 * s20 - s10 * s22, s00 * s22 - s02 * s20, s02 * s10 - s00 * s12
    m20, m21, m22 = s10 * s21 - s11 * s20, s01 * s20 - s00 * s21, s00 * s11 - s01 * s10
    det = s00 * m00 + s01 * m10 + s02 * m20
    if norm == 0.0 or det == 0.0 or not np.isfinite(det):
        return np.inf
    d = 1.0 / det
    inv_norm = d * max(abs(m00) + abs(m10) + abs(m20), abs(m01) + abs(m11) + abs(m21),
                       abs(m02) + abs(m12) + abs(m22))
    cnd = norm * abs(inv_norm)
    if cnd > max_cond:
        return cnd
    cmat[1, 0], cmat[1, 1], cmat[1, 2] = inv_h * m10 * d, inv_h * m11 * d * hi, inv_h * m12 * d * hi
    cmat[2, 0], cmat[2, 1], cmat[2, 2] = inv_h * m20 * d, inv_h * m21 * d * hi, inv_h * m22 * d * hi
    return cnd


PAIR_HEADROOM_DIVISOR, PAIR_HEADROOM_MIN = 32, 32
"""Slots a chunk gets beyond its active pairs of the last call: a thirty-second of them plus 32 (a chunk of
CHUNK particles, ~3 000 pairs at h = 1.1 dx, gains or loses far fewer in one step)."""


@njit(cache=True, inline="always")
def _chunk_offsets(chunk_used, chunk_start):
    """chunk_start[ch]: chunk ch's first slot in the compact pair arrays, from its active pairs of the last call
    (chunk_used) with head-room; chunk_start[-1] is the size the pair arrays need."""
    chunk_start[0] = 0
    for ch in range(chunk_used.shape[0]):
        used = chunk_used[ch]
        chunk_start[ch + 1] = chunk_start[ch] + used + used // PAIR_HEADROOM_DIVISOR + PAIR_HEADROOM_MIN


@njit(cache=True, parallel=True)
def _gradient_weights_2d(x, vol, h, length, start, index, kernel, method, max_cond, weight_from, operator_rows,
                         weight, chunk_used, chunk_start, active, grad_weight, dw_r, pair_weight, active_start, end,
                         cond, status, coverage):
    """Per-pair gradient weights of the chosen method in 2D, for solvers that need only gradients.

    With the difference form every method's gradient is ∇f_i = Σ_j g_ij (f_j − f_i), where
    g_ij = C_i[1:] · φ_ij ΔV_j (o_i has no gradient part). Fills weight (P,) with W_ij ΔV_j
    (for Shepard averages), cond, status (N,), and coverage (N,): the smallest eigenvalue of
    the symmetrised moment block Σ_j (x_j − x_i) ⊗ ∇_i W_ij ΔV_j, ≈ 1 inside the fluid and
    ≲ 0.5 where the support is cut (free surface; Marrone et al. 2010).

    Only what the solver uses is formed: weight for particles i >= weight_from (walls; the
    fluid only for the Shepard filter), the operator (moments, C_i, g_ij, cond, status,
    coverage) for i < operator_rows — the particles whose gradients are taken; the others
    keep cond, status and coverage as they are and get no active pairs. The Verlet list (start, index) has a
    skin: weight keeps its layout (0 beyond the support), and the pairs inside the support (about 12 of
    20 per particle on a lattice) are stored compactly: active[active_start[i]:end[i]] with their g_ij in
    grad_weight, in list order, so sums over them add the same terms in the same order as sums over the
    whole list. The pair arrays are shared out by chunks of particles (fpm_core/parallel.py): chunk ch
    writes from chunk_start[ch], set here from chunk_used (each chunk's active pairs of the last call) with
    head-room (_chunk_offsets), and chunk_used gets this call's counts. Returns False if a chunk's pairs did
    not fit (its particles are left unfinished): chunk_start[-1] is then the size the pair arrays need, and a
    second call with arrays at least that long fills everything.
    If dw_r has pair entries it gets W'(r_ij)/r_ij (0 at r = 0) at the same places as grad_weight,
    for the pair terms that need the kernel gradient (x_i − x_j) W'/r (passes._pair_pass), and if
    pair_weight has them it gets W_ij ΔV_j there (the self-coupling term of the pair pass).
    """
    _chunk_offsets(chunk_used, chunk_start)
    for ch in prange(chunk_count(x.shape[0])):  # a thin shell (fpm_core/parallel.py)
        _gradient_weights_chunk(np.int64(ch), x, vol, h, length, start, index, kernel, method, max_cond, weight_from,
                                operator_rows, weight, chunk_start, active, grad_weight, dw_r, pair_weight,
                                active_start, end, chunk_used, cond, status, coverage)
    fits = True
    for ch in range(chunk_used.shape[0]):
        fits = fits and chunk_start[ch] + chunk_used[ch] <= min(chunk_start[ch + 1], active.shape[0])
    if not fits:
        _chunk_offsets(chunk_used, chunk_start)
    return fits


@njit(cache=True, inline="always")
def _active_count(x, i, index, lo, hi, lx, ly, inv_lx, inv_ly, r2_cut):
    """Pairs of i's list segment lo..hi inside the support (the distance test of _gradient_weights_chunk)."""
    count = 0
    for k in range(lo, hi):
        dx, dy = _offset_2d(x, i, index[k], lx, ly, inv_lx, inv_ly)
        if dx * dx + dy * dy <= r2_cut:
            count += 1
    return count


@njit(cache=True, error_model="numpy")
def _gradient_weights_chunk(ch, x, vol, h, length, start, index, kernel, method, max_cond, weight_from,
                            operator_rows, weight, chunk_start, active, grad_weight, dw_r, pair_weight, active_start,
                            end, chunk_used, cond, status, coverage):
    """_gradient_weights_2d for the particles of chunk ch (scratch arrays allocated once per chunk)."""
    lx, ly = length[0], length[1]
    inv_lx = 1.0 / lx if lx > 0.0 else 0.0
    inv_ly = 1.0 / ly if ly > 0.0 else 0.0
    keep_dw_r = dw_r.shape[0] > 0
    keep_pair_weight = pair_weight.shape[0] > 0
    a, s, inv, work = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    cmat, offset = np.empty((3, 3)), np.empty(3)
    phi = np.empty((0, 3))
    room = min(chunk_start[ch + 1], active.shape[0])  # the chunk's slots end here
    fits = True
    k_out = chunk_start[ch]
    first, last = chunk_bounds(ch, x.shape[0])
    for i in range(first, last):
        lo, hi = start[i], start[i + 1]
        if phi.shape[0] < hi - lo:
            phi = np.empty((2 * (hi - lo), 3))
        h_i = h[i]
        inv_h = 1.0 / h_i
        # the margin keeps every pair the kernel itself would count (q < 2 after rounding)
        r2_cut = (SUPPORT * h_i) ** 2 * (1.0 + 1e-12)
        norm = _normalisation(kernel, 2, h_i)
        if i >= operator_rows:  # weights only: no gradient is taken at this particle
            for k in range(lo, hi):
                j = index[k]
                dx, dy = _offset_2d(x, i, j, lx, ly, inv_lx, inv_ly)
                r2 = dx * dx + dy * dy
                weight[k] = 0.0 if r2 > r2_cut else \
                    _w_and_dw(kernel, 2, np.sqrt(r2) * inv_h, norm, inv_h)[0] * vol[j]
            active_start[i] = end[i] = k_out
            continue
        if not fits or k_out + hi - lo > room:  # the list bounds the active pairs; near the end, count them
            count = _active_count(x, i, index, lo, hi, lx, ly, inv_lx, inv_ly, r2_cut)
            if not fits or k_out + count > room:  # no room: only count the chunk's pairs from here on
                fits = False
                k_out += count
                continue
        a00 = _w_and_dw(kernel, 2, 0.0, norm, inv_h)[0] * vol[i]
        a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
        k_first = k_out
        for k in range(lo, hi):
            j = index[k]
            dx, dy = _offset_2d(x, i, j, lx, ly, inv_lx, inv_ly)
            r2 = dx * dx + dy * dy
            if r2 > r2_cut:  # W = ∇W = 0: the pair adds nothing
                if i >= weight_from:
                    weight[k] = 0.0
                continue
            r = np.sqrt(r2)
            w, dw = _w_and_dw(kernel, 2, r * inv_h, norm, inv_h)
            p0 = w * vol[j]
            f = dw / r if r > 0.0 else 0.0
            gv = -f * vol[j]
            p1, p2 = gv * dx, gv * dy
            if i >= weight_from:
                weight[k] = p0
            row = k_out - k_first
            phi[row, 0], phi[row, 1], phi[row, 2] = p0, p1, p2
            active[k_out] = j
            if keep_dw_r:
                dw_r[k_out] = f
            if keep_pair_weight:
                pair_weight[k_out] = p0
            k_out += 1
            a00 += p0
            a01 += p0 * dx
            a02 += p0 * dy
            a10 += p1
            a11 += p1 * dx
            a12 += p1 * dy
            a20 += p2
            a21 += p2 * dx
            a22 += p2 * dy
        active_start[i] = k_first
        end[i] = k_out
        a[0, 0], a[0, 1], a[0, 2] = a00, a01, a02
        a[1, 0], a[1, 1], a[1, 2] = a10, a11, a12
        a[2, 0], a[2, 1], a[2, 2] = a20, a21, a22
        coverage[i] = _min_eigenvalue(a, 2)
        cnd = _fpm_gradient_rows_2d(a, h_i, max_cond, cmat) if method == 2 else np.inf
        if cnd <= max_cond:
            cond[i], status[i] = cnd, AS_REQUESTED
        else:  # SPH and CSPM, and FPM's fallbacks
            cnd, st = _factor(a, h_i, min(method, 1), max_cond, True, cmat, offset, s, inv, work)
            cond[i] = cnd
            status[i] = CSPM_FALLBACK if method == 2 and st == AS_REQUESTED else st
        c10, c11, c12 = cmat[1, 0], cmat[1, 1], cmat[1, 2]
        c20, c21, c22 = cmat[2, 0], cmat[2, 1], cmat[2, 2]
        for k in range(k_first, k_out):
            row = k - k_first
            p0, p1, p2 = phi[row, 0], phi[row, 1], phi[row, 2]
            grad_weight[k, 0] = c10 * p0 + c11 * p1 + c12 * p2
            grad_weight[k, 1] = c20 * p0 + c21 * p1 + c22 * p2
    chunk_used[ch] = k_out - chunk_start[ch]


@njit(cache=True, inline="always")
def _gradient_at(i, f, start, end, active, grad_weight, out):
    """out[i, q, :] = Σ_j g_ij (f_j[q] − f_i[q]) over active[start[i]:end[i]], every column q of f (2D)."""
    for q in range(f.shape[1]):
        gx = 0.0
        gy = 0.0
        fi = f[i, q]
        for k in range(start[i], end[i]):
            df = f[active[k], q] - fi
            gx += df * grad_weight[k, 0]
            gy += df * grad_weight[k, 1]
        out[i, q, 0] = gx
        out[i, q, 1] = gy


@njit(cache=True, parallel=True)
def _apply(f, start, index, phi, cmat, offset):
    n, nf = f.shape
    m = phi.shape[1]
    out = np.empty((n, nf, m))
    for ch in prange(chunk_count(n)):  # a thin shell (fpm_core/parallel.py)
        _apply_chunk(np.int64(ch), f, start, index, phi, cmat, offset, out)
    return out


@njit(cache=True, error_model="numpy")
def _apply_chunk(ch, f, start, index, phi, cmat, offset, out):
    """_apply for the particles of chunk ch, into out."""
    nf, m = f.shape[1], phi.shape[1]
    b = np.empty((nf, m))
    lo, hi = chunk_bounds(ch, f.shape[0])
    for i in range(lo, hi):
        b[:, :] = 0.0
        for k in range(start[i], start[i + 1]):
            j = index[k]
            for q in range(nf):
                df = f[j, q] - f[i, q]
                for mm in range(m):
                    b[q, mm] += df * phi[k, mm]
        for q in range(nf):
            for r in range(m):
                acc = f[i, q] * offset[i, r]
                for c in range(m):
                    acc += cmat[i, r, c] * b[q, c]
                out[i, q, r] = acc


@dataclass(frozen=True)
class LocalOperators:
    """The per-particle maps of one method on one particle set, reusable for any field."""

    neighbours: Neighbours
    phi: np.ndarray  # (P, d+1) basis·ΔV per neighbour pair
    matrix: np.ndarray  # (N, d+1, d+1) C_i
    offset: np.ndarray  # (N, d+1) o_i
    condition: np.ndarray  # (N,) condition of the matrix inverted (1.0 where none)
    status: np.ndarray  # (N,) 0 as requested, 1 CSPM fallback, 2 Shepard/SPH fallback

    @property
    def fallback_count(self) -> int:
        return int(np.count_nonzero(self.status))

    def apply(self, f) -> tuple[np.ndarray, np.ndarray]:
        """Value and gradient of samples f: (N,) -> (N,), (N, d); (N, K) -> (N, K), (N, K, d)."""
        f = np.asarray(f, dtype=np.float64)
        n = self.matrix.shape[0]
        if f.shape[:1] != (n,) or f.ndim not in (1, 2):
            raise ValueError(f"field must have shape ({n},) or ({n}, K), got {f.shape}")
        if not np.all(np.isfinite(f)):
            raise ValueError("field contains NaN or inf")
        out = _apply(np.ascontiguousarray(f.reshape(n, -1)), self.neighbours.start, self.neighbours.index,
                     self.phi, self.matrix, self.offset)
        if f.ndim == 1:
            return out[:, 0, 0], out[:, 0, 1:]
        return out[:, :, 0], out[:, :, 1:]


def local_operators(x, volume, h, method: str = "fpm", kernel: str = "cubic_spline", periodic=None,
                    max_condition: float = DEFAULT_MAX_CONDITION) -> LocalOperators:
    """Build and factor the local matrices of ``method`` once (see the module docstring)."""
    x = check_points(x)
    n, dim = x.shape
    volume = _per_particle(volume, n, "volume")
    h = _per_particle(h, n, "h")
    if not max_condition >= 1.0:
        raise ValueError("max_condition must be >= 1")
    neighbours = find_neighbours(x, SUPPORT * h, periodic)
    box = Box.from_periodic(periodic, dim)
    parts = _build_operators(box.wrap(x), volume, h, box.length, neighbours.start, neighbours.index,
                             kernel_id(kernel), method_id(method), float(max_condition), False)
    return LocalOperators(neighbours, *parts)


def approximate(x, volume, f, h, method: str = "fpm", kernel: str = "cubic_spline", periodic=None):
    """Value, gradient and local-matrix condition of samples f at every particle.

    x: (N, d) positions (m); volume: (N,) lumped volumes m/ρ (m^d); f: (N,) or (N, K);
    h: smoothing length (m), scalar or (N,); periodic: None or per axis None or (lo, hi).
    Returns value like f, gradient (N, d) or (N, K, d) in f-units per m, condition (N,).
    Use :func:`local_operators` to reuse the factorisation or see fallback counts.
    """
    ops = local_operators(x, volume, h, method, kernel, periodic)
    value, gradient = ops.apply(f)
    return value, gradient, ops.condition


def _per_particle(a, n: int, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim > 1 or (a.ndim == 1 and a.shape[0] != n):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {a.shape}")
    a = np.ascontiguousarray(np.broadcast_to(a, (n,)))
    if not np.all(np.isfinite(a)) or not np.all(a > 0):
        raise ValueError(f"{name} must be positive and finite")
    return a


PROBE_VOLUME_FRACTION = 1e-12
"""Probe points join the particle set with this fraction of the mean volume: their own
approximation is unaffected (FPM's value does not depend on the probe's sample), and their
effect on the particles' local matrices is far below round-off of any measured quantity."""


def probe(x, volume, f, h, points, method: str = "fpm", kernel: str = "cubic_spline", periodic=None):
    """Value and gradient of particle samples f at arbitrary points (e.g. centreline profiles).

    points: (M, d) in m. Returns value (M,) or (M, K) and gradient (M, d) or (M, K, d).
    """
    x = check_points(x)
    points = check_points(points)
    n = x.shape[0]
    if points.shape[1] != x.shape[1]:
        raise ValueError(f"points must have {x.shape[1]} columns, got {points.shape[1]}")
    volume = _per_particle(volume, n, "volume")
    h = _per_particle(h, n, "h")
    f = np.asarray(f, dtype=np.float64)
    probe_vol = np.full(len(points), PROBE_VOLUME_FRACTION * volume.mean())
    probe_h = np.full(len(points), h.mean())
    zeros = np.zeros((len(points),) + f.shape[1:])
    ops = local_operators(np.vstack([x, points]), np.concatenate([volume, probe_vol]),
                          np.concatenate([h, probe_h]), method, kernel, periodic)
    value, gradient = ops.apply(np.concatenate([f, zeros]))
    return value[n:], gradient[n:]


QUADRATIC_MIN_PIVOT = 1e-10
"""A Cholesky pivot of the quadratic-fit matrix below this × its largest diagonal entry: singular."""


@njit(cache=True, parallel=True)
def _laplacian_weights(x, vol, h, length, start, end, index, kernel, count, weight):
    """Per-pair weights of a direct Laplacian from the kernel-weighted quadratic fit about i (2D).

    ∇²f_i = Σ_j λ_ij (f_j − f_i) is exact for every quadratic field: λ_ij = 2 zᵀ P_j W_ij ΔV_j / h²
    with M z = e_ξξ + e_ηη, P = [1, ξ, η, ξ², ξη, η²] (offsets in units of h) and M = Σ_j P_j
    P_jᵀ W_ij ΔV_j, i's own sample included (M is symmetric, so zᵀ is the sum of the ξξ and ηη
    rows of M⁻¹). Unlike the nested operator (Eq. 21) it sees the grid-scale zig-zag (≈ −4/dx² per
    axis). Pairs index[start[i]:end[i]] of the first ``count`` particles; weight has that layout.
    Zero weights where M is singular or nearly so (too few neighbours): its Cholesky factor has a
    pivot below QUADRATIC_MIN_PIVOT × max diag(M).
    """
    for ch in prange(chunk_count(count)):  # a thin shell (fpm_core/parallel.py)
        _laplacian_weights_chunk(np.int64(ch), x, vol, h, length, start, end, index, kernel, count, weight)


@njit(cache=True, error_model="numpy")
def _laplacian_weights_chunk(ch, x, vol, h, length, start, end, index, kernel, count, weight):
    """_laplacian_weights for the particles of chunk ch."""
    m = 6
    a, z = np.empty((m, m)), np.empty(m)
    basis = np.empty((0, m))
    first, last = chunk_bounds(ch, count)
    for i in range(first, last):
        lo, hi = start[i], end[i]
        if basis.shape[0] < hi - lo:
            basis = np.empty((2 * (hi - lo), m))
        inv_h = 1.0 / h[i]
        norm = _normalisation(kernel, 2, h[i])
        a[:, :] = 0.0
        a[0, 0] = _w_and_dw(kernel, 2, 0.0, norm, inv_h)[0] * vol[i]
        for k in range(lo, hi):
            row = basis[k - lo]
            w = _quadratic_basis(i, index[k], x, length, inv_h, kernel, norm, vol, row)
            for r in range(m):
                for c in range(r + 1):
                    a[r, c] += w * row[r] * row[c]
            for c in range(m):
                row[c] *= w  # keep P_j W_ij ΔV_j for the weights
        if not _cholesky_solve_laplacian(a, z):
            for k in range(lo, hi):
                weight[k] = 0.0
            continue
        scale = 2.0 * inv_h * inv_h
        for k in range(lo, hi):
            row = basis[k - lo]
            acc = 0.0
            for c in range(m):
                acc += z[c] * row[c]
            weight[k] = scale * acc


@njit(cache=True, inline="always")
def _cholesky_solve_laplacian(a, z):
    """Solve M z = e_3 + e_5 in place (M's lower triangle in a, overwritten by L); False if singular."""
    m = a.shape[0]
    biggest = 0.0
    for r in range(m):
        biggest = max(biggest, a[r, r])
    for c in range(m):
        d = a[c, c]
        for k in range(c):
            d -= a[c, k] * a[c, k]
        if d <= QUADRATIC_MIN_PIVOT * biggest:
            return False
        d = np.sqrt(d)
        a[c, c] = d
        for r in range(c + 1, m):
            acc = a[r, c]
            for k in range(c):
                acc -= a[r, k] * a[c, k]
            a[r, c] = acc / d
    for r in range(m):  # L y = e_3 + e_5
        acc = 1.0 if r == 3 or r == 5 else 0.0
        for k in range(r):
            acc -= a[r, k] * z[k]
        z[r] = acc / a[r, r]
    for r in range(m - 1, -1, -1):  # Lᵀ z = y
        acc = z[r]
        for k in range(r + 1, m):
            acc -= a[k, r] * z[k]
        z[r] = acc / a[r, r]
    return True


@njit(cache=True, inline="always")
def _quadratic_basis(i, j, x, length, inv_h, kernel, norm, vol, p):
    """Fill p with [1, ξ, η, ξ², ξη, η²] of x_j − x_i (units of h); return W_ij ΔV_j."""
    xi = x[j, 0] - x[i, 0]
    eta = x[j, 1] - x[i, 1]
    if length[0] > 0.0:
        xi -= length[0] * np.floor(xi / length[0] + 0.5)
    if length[1] > 0.0:
        eta -= length[1] * np.floor(eta / length[1] + 0.5)
    xi *= inv_h
    eta *= inv_h
    p[0], p[1], p[2], p[3], p[4], p[5] = 1.0, xi, eta, xi * xi, xi * eta, eta * eta
    return _w_and_dw(kernel, 2, np.sqrt(xi * xi + eta * eta), norm, inv_h)[0] * vol[j]
