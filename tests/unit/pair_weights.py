"""The solver's weights kernel on its compact pair arrays, for the tests of the kernels that read them."""

from types import SimpleNamespace

import numpy as np

from fpm_core.operators import DEFAULT_MAX_CONDITION, _gradient_weights_2d
from fpm_core.parallel import chunk_count


def solver_weights(x, vol, h, length, start, index, kernel=0, method=2, weight_from=0, operator_rows=None,
                   dw_r=False, pair_weight=False, capacity=0):
    """W_ij ΔV_j in the list's layout and the active pairs (compact, from active_start to end) with their g_ij
    (and W'/r, W ΔV if asked), as FlowSolver._weights forms them: the pair arrays start with ``capacity`` slots and
    grow to what a call reports it needs. ``calls`` counts the kernel's calls."""
    n = len(x)
    operator_rows = n if operator_rows is None else operator_rows
    out = SimpleNamespace(weight=np.empty(index.size), chunk_used=np.zeros(chunk_count(n), np.int64),
                          chunk_start=np.zeros(chunk_count(n) + 1, np.int64), active_start=np.empty(n, np.int32),
                          end=np.empty(n, np.int32), cond=np.ones(n), status=np.zeros(n, np.int8),
                          coverage=np.ones(n), calls=0)
    while True:
        out.active, out.grad_weight = np.empty(capacity, np.int32), np.empty((capacity, 2))
        out.dw_r, out.pair_weight = np.empty(capacity if dw_r else 0), np.empty(capacity if pair_weight else 0)
        out.calls += 1
        if _gradient_weights_2d(x, vol, h, length, start, index, kernel, method, DEFAULT_MAX_CONDITION, weight_from,
                                operator_rows, out.weight, out.chunk_used, out.chunk_start, out.active,
                                out.grad_weight, out.dw_r, out.pair_weight, out.active_start, out.end, out.cond,
                                out.status, out.coverage):
            return out
        capacity = int(out.chunk_start[-1])
