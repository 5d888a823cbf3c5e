"""The chunks of fpm_core/parallel.py's thin prange shells cover every particle exactly once."""

import numpy as np
import pytest
from numba import njit

from fpm_core.parallel import CHUNK, chunk_bounds, chunk_count


@njit
def _covered(n):
    hits = np.zeros(n, dtype=np.int64)
    for ch in range(chunk_count(n)):
        lo, hi = chunk_bounds(ch, n)
        for i in range(lo, hi):
            hits[i] += 1
    return hits


@pytest.mark.parametrize("n", [1, CHUNK - 1, CHUNK, CHUNK + 1, 5 * CHUNK + 3])
def test_chunks_cover_every_particle_once(n):
    assert np.array_equal(_covered(n), np.ones(n, dtype=np.int64))

