"""Cell-linked-list neighbour search in O(N), 1D/2D/3D, with periodic axes.

The list is a gather list in CSR form: the neighbours of particle i are
``index[start[i]:start[i+1]]``, every j != i with |x_j − x_i| < radius_i, where the
distance uses the minimum image across periodic axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .parallel import chunk_bounds, chunk_count

MAX_CELLS_PER_PARTICLE = 8
"""Cap on cells per particle: a stray far particle coarsens the grid instead of exhausting memory."""


@dataclass(frozen=True)
class Neighbours:
    start: np.ndarray  # (N+1,) int64
    index: np.ndarray  # (P,) int32

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.start)

    def of(self, i: int) -> np.ndarray:
        return self.index[self.start[i] : self.start[i + 1]]


@dataclass(frozen=True)
class Box:
    """Periodic description per axis: ``length[a] > 0`` means axis a is periodic on [lo, lo+length)."""

    lo: np.ndarray  # (d,)
    length: np.ndarray  # (d,), 0 for non-periodic axes

    @staticmethod
    def from_periodic(periodic, dim: int) -> "Box":
        lo = np.zeros(dim)
        length = np.zeros(dim)
        if periodic is None:
            return Box(lo, length)
        if len(periodic) != dim:
            raise ValueError(f"periodic must give one entry per axis ({dim}), got {len(periodic)}")
        for a, axis in enumerate(periodic):
            if axis is None:
                continue
            a_lo, a_hi = float(axis[0]), float(axis[1])
            if not a_hi > a_lo:
                raise ValueError(f"periodic interval on axis {a} must have hi > lo, got {axis}")
            lo[a], length[a] = a_lo, a_hi - a_lo
        return Box(lo, length)

    def wrap(self, x: np.ndarray) -> np.ndarray:
        """Positions mapped into the periodic intervals (non-periodic axes untouched)."""
        out = x.copy()
        for a in np.flatnonzero(self.length > 0):
            out[:, a] = self.lo[a] + np.mod(x[:, a] - self.lo[a], self.length[a])
        return out


@njit(cache=True)
def _extent(x, a):
    """(min, max) of column a: a loop, not x[:, a].min(), whose strided reductions cost seconds to compile."""
    lo = hi = x[0, a]
    for i in range(1, x.shape[0]):
        lo = min(lo, x[i, a])
        hi = max(hi, x[i, a])
    return lo, hi


@njit(cache=True)
def _grid(x, radius_max, lo_p, length):
    """Cell origin, size and count per axis (3 axes, unused ones have one cell)."""
    n, dim = x.shape
    # the allocations _build makes too: each other allocator and dtype is one more compilation (~0.1 s)
    origin = np.zeros(3)
    size = np.zeros(3)
    ncell = np.zeros(3, dtype=np.int64)
    for a in range(3):
        size[a] = 1.0
        ncell[a] = 1
    for a in range(dim):
        if length[a] > 0.0:
            ncell[a] = max(1, int(length[a] / radius_max))
            origin[a] = lo_p[a]
            size[a] = length[a] / ncell[a]
        else:
            lo, hi = _extent(x, a)
            ncell[a] = int((hi - lo) / radius_max) + 1
            origin[a] = lo
            size[a] = radius_max
    total = ncell[0] * ncell[1] * ncell[2]
    limit = max(MAX_CELLS_PER_PARTICLE * n, 4096)
    while total > limit:  # coarsen: cells stay >= radius, so the search stays exact
        total = 1
        for a in range(dim):
            if ncell[a] > 1:
                ncell[a] = (ncell[a] + 1) // 2
                size[a] = length[a] / ncell[a] if length[a] > 0.0 else size[a] * 2.0
            total *= ncell[a]
    return origin, size, ncell


@njit(cache=True)
def _sort_into_cells(x, origin, size, ncell, lead):
    """Stable counting sort into cells (a cell's particles in index order); cell_lead[c] ends cell c's j < lead."""
    n, dim = x.shape
    coord = np.zeros((n, 3), dtype=np.int64)
    cell = np.empty(n, dtype=np.int64)
    for i in range(n):
        for a in range(dim):
            c = int((x[i, a] - origin[a]) / size[a])
            coord[i, a] = min(max(c, 0), ncell[a] - 1)
        cell[i] = coord[i, 0] + ncell[0] * (coord[i, 1] + ncell[1] * coord[i, 2])
    ncells = ncell[0] * ncell[1] * ncell[2]
    cell_start = np.zeros(ncells + 1, dtype=np.int64)
    for i in range(n):
        cell_start[cell[i] + 1] += 1
    for c in range(ncells):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(lead):
        order[fill[cell[i]]] = i
        fill[cell[i]] += 1
    cell_lead = fill.copy()
    for i in range(lead, n):
        order[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return coord, cell_start, cell_lead, order


@njit(cache=True, inline="always")
def _cell_range(c, nc, reach, fold):
    """The cells to visit along one axis: every cell once on a folded axis, else c ± reach."""
    if fold:
        return 0, nc
    return c - reach, c + reach + 1


@njit(cache=True, inline="always")
def _neighbour_cell(c, nc, length, fold):
    """Cell index along one axis, the periodic image shift of its particles, and whether it exists.

    A periodic axis of fewer than 3 cells is folded: its cells are visited once each and the
    image is chosen per pair (minimum image), so no pair or self image is listed twice.
    """
    if length > 0.0:
        if fold:
            return c, 0.0, True
        if c < 0:
            return c + nc, -length, True
        if c >= nc:
            return c - nc, length, True
        return c, 0.0, True
    return c, 0.0, 0 <= c < nc


@njit(cache=True, parallel=True)
def _scan(x3, xs3, radius, length3, reach, fold, coord, cell_start, cell_lead, order, ncell, lead, start, index, fill):
    """Count (fill=False) or write (fill=True) the neighbours of every particle.

    x3 holds the positions padded to three axes (zeros), xs3 the same in cell order, so a
    cell's candidates are read contiguously; a periodic neighbour cell shifts its candidates
    by ±length (the minimum image for every pair inside the radius), a folded axis takes the
    minimum image per pair (see _neighbour_cell). Particles i >= lead
    read only the candidates j < lead of each cell (a prefix: cells are sorted stably).
    Both passes test without branching on the outcome: the count adds the test (and takes
    i itself off at the end), the fill writes every candidate at the next free slot and
    advances on a hit, stopping at the row's count, so a row never writes past its end.
    """
    n = x3.shape[0]
    counts = np.zeros(n, dtype=np.int64)
    for ch in prange(chunk_count(n)):  # a thin shell (fpm_core/parallel.py)
        _scan_chunk(np.int64(ch), x3, xs3, radius, length3, reach, fold, coord, cell_start, cell_lead, order, ncell,
                    lead, start, index, fill, counts)
    return counts


@njit(cache=True, error_model="numpy")
def _scan_chunk(ch, x3, xs3, radius, length3, reach, fold, coord, cell_start, cell_lead, order, ncell, lead, start,
                index, fill, counts):
    """_scan for the particles of chunk ch, their counts into counts."""
    # the box read once: index is written in the loops, and for all the compiler knows it could alias these
    l0, l1, l2 = length3[0], length3[1], length3[2]
    f0, f1, f2 = fold[0], fold[1], fold[2]
    n0, n1, n2 = ncell[0], ncell[1], ncell[2]
    lo, hi = chunk_bounds(ch, x3.shape[0])
    for i in range(lo, hi):
        total = start[i + 1] - start[i] if fill else 0
        if fill and total == 0:
            continue
        r2max = radius[i] * radius[i]
        px, py, pz = x3[i, 0], x3[i, 1], x3[i, 2]
        restricted = i >= lead
        k = start[i]
        c = 0
        z0, z1 = _cell_range(coord[i, 2], n2, reach[2], f2)
        y0, y1 = _cell_range(coord[i, 1], n1, reach[1], f1)
        x0, x1 = _cell_range(coord[i, 0], n0, reach[0], f0)
        for gz in range(z0, z1):
            cz, sz, okz = _neighbour_cell(gz, n2, l2, f2)
            for gy in range(y0, y1):
                cy, sy, oky = _neighbour_cell(gy, n1, l1, f1)
                for gx in range(x0, x1):
                    cx, sx, okx = _neighbour_cell(gx, n0, l0, f0)
                    if not (okx and oky and okz) or (fill and c == total):
                        continue
                    cid = cx + n0 * (cy + n1 * cz)
                    for s in range(cell_start[cid], cell_lead[cid] if restricted else cell_start[cid + 1]):
                        d0 = xs3[s, 0] + sx - px
                        d1 = xs3[s, 1] + sy - py
                        d2 = xs3[s, 2] + sz - pz
                        if f0:
                            d0 -= l0 * np.floor(d0 / l0 + 0.5)
                        if f1:
                            d1 -= l1 * np.floor(d1 / l1 + 0.5)
                        if f2:
                            d2 -= l2 * np.floor(d2 / l2 + 0.5)
                        inside = d0 * d0 + d1 * d1 + d2 * d2 < r2max
                        if fill:
                            j = order[s]
                            index[k + c] = j
                            c += inside & (j != i)
                            if c == total:
                                break
                        else:
                            c += inside
        # the count includes i itself (distance 0) where i lists all particles
        counts[i] = c if fill or restricted else max(c - 1, 0)


@njit(cache=True)
def _build(x, radius, lo_p, length, lead):
    """The gather list (start, index) of positions x; particles i >= lead list only neighbours j < lead."""
    if lead < 0 or lead > x.shape[0]:
        raise ValueError("lead must be in 0..len(x)")
    n, dim = x.shape
    radius_max = radius[0]
    for i in range(n):
        radius_max = max(radius_max, radius[i])
    origin, size, ncell = _grid(x, radius_max, lo_p, length)
    coord, cell_start, cell_lead, order = _sort_into_cells(x, origin, size, ncell, lead)
    # element loops instead of slice assignments, whose shape checks cost seconds to compile
    x3 = np.zeros((n, 3))
    xs3 = np.zeros((n, 3))
    for i in range(n):
        for a in range(dim):
            x3[i, a] = x[i, a]
            xs3[i, a] = x[order[i], a]
    length3 = np.zeros(3)
    reach = np.zeros(3, dtype=np.int64)
    for a in range(dim):
        length3[a] = length[a]
        reach[a] = 1
    fold = (length3 > 0.0) & (ncell < 3)
    start = np.zeros(n + 1, dtype=np.int64)
    index = np.empty(0, dtype=np.int32)  # as the fill's: one allocator compiled
    # count, then fill: a loop variable, not the literals False and True, so _scan is compiled once
    for fill in (False, True):
        counts = _scan(x3, xs3, radius, length3, reach, fold, coord, cell_start, cell_lead, order, ncell, lead,
                       start, index, fill)
        if not fill:
            for i in range(n):
                start[i + 1] = start[i] + counts[i]
            index = np.empty(start[n], dtype=np.int32)
    return start, index


def check_points(x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] not in (1, 2, 3):
        raise ValueError(f"positions must have shape (N, d) with d in 1..3, got {x.shape}")
    if x.shape[0] == 0:
        raise ValueError("no particles")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions contain NaN or inf")
    return np.ascontiguousarray(x)


def find_neighbours(x, radius, periodic=None) -> Neighbours:
    """All j != i with |x_j − x_i| < radius_i (gather), in O(N) with a cell-linked list.

    x: (N, d) positions in m; radius: scalar or (N,) search radius in m; periodic: None,
    or per axis None or (lo, hi). Periodic axes need radius < (hi − lo)/2 (unique image).
    """
    x = check_points(x)
    box = Box.from_periodic(periodic, x.shape[1])
    radius = np.ascontiguousarray(np.broadcast_to(np.asarray(radius, dtype=np.float64), (x.shape[0],)))
    if not np.all(radius > 0) or not np.all(np.isfinite(radius)):
        raise ValueError("search radius must be positive and finite")
    periodic_axes = box.length > 0
    if np.any(2.0 * radius.max() >= box.length[periodic_axes]):
        raise ValueError("search radius must be below half the periodic length (minimum image)")
    start, index = _build(box.wrap(x), radius, box.lo, box.length, x.shape[0])
    return Neighbours(start, index)
