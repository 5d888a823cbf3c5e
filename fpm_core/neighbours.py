"""Cell-linked-list neighbour search in O(N), 1D/2D/3D, with periodic axes.

The list is a gather list in CSR form: the neighbours of particle i are
``index[start[i]:start[i+1]]``, every j != i with |x_j − x_i| < radius_i, where the
distance uses the minimum image across periodic axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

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
def _grid(x, radius_max, lo_p, length):
    """Cell origin, size and count per axis (3 axes, unused ones have one cell)."""
    n, dim = x.shape
    origin = np.zeros(3)
    size = np.ones(3)
    ncell = np.ones(3, dtype=np.int64)
    for a in range(dim):
        if length[a] > 0.0:
            ncell[a] = max(1, int(length[a] / radius_max))
            origin[a] = lo_p[a]
            size[a] = length[a] / ncell[a]
        else:
            lo = x[:, a].min()
            hi = x[:, a].max()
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
def _sort_into_cells(x, origin, size, ncell):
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
    for i in range(n):
        order[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return coord, cell_start, order


@njit(cache=True)
def _axis_offsets(ncell, length, dim):
    """Neighbour-cell offsets per axis without duplicates when a periodic axis has < 3 cells."""
    offs = np.zeros((3, 3), dtype=np.int64)
    nof = np.ones(3, dtype=np.int64)
    for a in range(dim):
        if length[a] > 0.0 and ncell[a] < 3:
            nof[a] = ncell[a]
            for k in range(ncell[a]):
                offs[a, k] = k
        else:
            nof[a] = 3
            offs[a, 0], offs[a, 1], offs[a, 2] = -1, 0, 1
    return offs, nof


@njit(cache=True, inline="always")
def _neighbour_cell(c, nc, length, fold):
    """Cell index along one axis, the periodic image shift of its particles, and whether it exists."""
    if length > 0.0:
        if fold:  # < 3 cells: the image is chosen per pair (minimum image)
            return c % nc, 0.0, True
        if c < 0:
            return c + nc, -length, True
        if c >= nc:
            return c - nc, length, True
        return c, 0.0, True
    return c, 0.0, 0 <= c < nc


@njit(cache=True, parallel=True)
def _scan(x, xs, radius, length, coord, cell_start, order, ncell, offs, nof, start, index, fill):
    """Count (fill=False) or write (fill=True) the neighbours of every particle.

    xs holds the positions in cell order, so a cell's candidates are read contiguously; a
    periodic neighbour cell shifts its candidates by ±length (the minimum image for every
    pair inside the radius, which is below a cell), except on axes of fewer than 3 cells.
    """
    n, dim = x.shape
    fold = np.zeros(3, dtype=np.bool_)
    for a in range(dim):
        fold[a] = length[a] > 0.0 and ncell[a] < 3
    counts = np.zeros(n, dtype=np.int64)
    for i in prange(n):
        r2max = radius[i] * radius[i]
        k = start[i] if fill else 0
        c = 0
        for oz in range(nof[2]):
            cz, sz, okz = _neighbour_cell(coord[i, 2] + offs[2, oz], ncell[2], length[2], fold[2])
            if not okz:
                continue
            for oy in range(nof[1]):
                cy, sy, oky = _neighbour_cell(coord[i, 1] + offs[1, oy], ncell[1], length[1], fold[1])
                if not oky:
                    continue
                for ox in range(nof[0]):
                    cx, sx, okx = _neighbour_cell(coord[i, 0] + offs[0, ox], ncell[0], length[0], fold[0])
                    if not okx:
                        continue
                    cid = cx + ncell[0] * (cy + ncell[1] * cz)
                    for s in range(cell_start[cid], cell_start[cid + 1]):
                        r2 = 0.0
                        for a in range(dim):
                            shift = sx if a == 0 else (sy if a == 1 else sz)
                            d = xs[s, a] + shift - x[i, a]
                            if fold[a]:
                                d -= length[a] * np.floor(d / length[a] + 0.5)
                            r2 += d * d
                        if r2 < r2max:
                            j = order[s]
                            if j != i:
                                if fill:
                                    index[k + c] = j
                                c += 1
        counts[i] = c
    return counts


@njit(cache=True)
def _build(x, radius, lo_p, length):
    origin, size, ncell = _grid(x, radius.max(), lo_p, length)
    coord, cell_start, order = _sort_into_cells(x, origin, size, ncell)
    offs, nof = _axis_offsets(ncell, length, x.shape[1])
    n = x.shape[0]
    empty = np.zeros(0, dtype=np.int32)
    start = np.zeros(n + 1, dtype=np.int64)
    xs = x[order]
    counts = _scan(x, xs, radius, length, coord, cell_start, order, ncell, offs, nof, start, empty, False)
    for i in range(n):
        start[i + 1] = start[i] + counts[i]
    index = np.empty(start[n], dtype=np.int32)
    _scan(x, xs, radius, length, coord, cell_start, order, ncell, offs, nof, start, index, True)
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
    start, index = _build(box.wrap(x), radius, box.lo, box.length)
    return Neighbours(start, index)
