"""The shape of the big parallel kernels (issue 14): a thin ``prange`` shell over chunks of particles.

Numba's parfor passes type a ``prange`` loop's body twice and copy it, and their cost grows with
the body (inlined helpers included). So the neighbour scan and the weights kernels only loop over
chunks of CHUNK particles and call a plain ``@njit`` function that does one chunk's work, compiled
once on its own:

- per chunk, not per particle: a call with tens of array arguments that LLVM does not inline
  costs ~0.1–0.2 µs, and per particle it made the solver's passes 1.3–9× slower (measured);
- the shell passes ``np.int64(ch)``: the parfor body types its loop index as uint64 where the
  shell's own typing sees int64, and each would be a compilation of its own;
- the chunk functions take ``error_model="numpy"``, the parfor body's (a division by zero gives
  inf or NaN, as the loop they replace did, not a Python exception).
"""

from __future__ import annotations

from numba import njit

CHUNK = 256
"""Particles per chunk: enough to amortise a call and a chunk's scratch arrays, few enough to share the work."""


@njit(cache=True, inline="always")
def chunk_count(n):
    """Chunks of CHUNK particles covering particles 0..n−1."""
    return (n + CHUNK - 1) // CHUNK


@njit(cache=True, inline="always")
def chunk_bounds(ch, n):
    """Particles lo..hi−1 of chunk ch (of n particles)."""
    lo = ch * CHUNK
    return lo, min(n, lo + CHUNK)
