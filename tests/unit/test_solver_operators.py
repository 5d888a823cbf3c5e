"""The solver's per-step gradient kernels (2D, Verlet list with skin) against the dense reference."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fpm_core import naive
from fpm_core.kernels import SUPPORT, kernel_id
from fpm_core.neighbours import Box, _build
from fpm_core.operators import DEFAULT_MAX_CONDITION, _gradient_at, _gradient_weights_2d, method_id

from .pair_weights import solver_weights


def solver_gradients(x, vol, h, f, method, kernel, periodic, skin):
    """Gradients of f the way the solver forms them: weights on a list of radius (2 + skin) h."""
    n = len(x)
    box = Box.from_periodic(periodic, 2)
    x = box.wrap(x)
    start, index = _build(x, (SUPPORT + skin) * h, box.lo, box.length, n)
    p = solver_weights(x, vol, h, box.length, start, index, kernel_id(kernel), method_id(method))
    grad = np.empty((n, f.shape[1], 2))
    for i in range(n):
        _gradient_at(i, f, p.active_start, p.end, p.active, p.grad_weight, grad)
    return grad, p.status, start, p, index, p.weight


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(30, 150),
    method=st.sampled_from(["fpm", "cspm", "sph"]),
    kernel=st.sampled_from(["cubic_spline", "wendland_c2"]),
    periodic_x=st.booleans(),
    skin=st.sampled_from([0.0, 0.2, 0.5]),
)
def test_solver_gradients_match_dense_reference(seed, n, method, kernel, periodic_x, skin):
    rng = np.random.default_rng(seed)
    x = rng.random((n, 2))
    vol = rng.uniform(0.5, 1.5, n) / n
    h = min(rng.uniform(1.5, 2.5) / np.sqrt(n), 0.15) * rng.uniform(0.9, 1.1, n)
    f = rng.normal(size=(n, 3))
    periodic = [(0.0, 1.0), None] if periodic_x else None
    grad, status, start, pairs, index, weight = solver_gradients(x, vol, h, f, method, kernel, periodic, skin)
    d = naive.displacements(x, periodic)
    r = np.linalg.norm(d, axis=2)
    np.fill_diagonal(r, np.inf)
    inside = r < SUPPORT * h[:, None]
    assert np.array_equal(pairs.end - pairs.active_start, inside.sum(axis=1))  # the skin pairs are dropped
    for i in range(n):  # the pairs inside the support, in the list's order
        in_list = index[start[i]:start[i + 1]]
        np.testing.assert_array_equal(pairs.active[pairs.active_start[i]:pairs.end[i]], in_list[inside[i, in_list]])
    rows = np.repeat(np.arange(n), np.diff(start))
    assert np.all(weight[~inside[rows, index]] == 0.0)
    if method == "sph":  # the solver uses the difference form Σ_j (f_j − f_i) ∇_i W_ij ΔV_j
        ref_grad = np.empty_like(grad)
        for i in range(n):
            _, g = naive.approximate(x, vol, f - f[i], h, "sph", kernel, periodic)
            ref_grad[i] = g[i]
        ok = np.ones(n, bool)
    else:
        _, ref_grad = naive.approximate(x, vol, f, h, method, kernel, periodic)
        ok = status == 0
    assert np.allclose(grad[ok], ref_grad[ok], rtol=1e-8, atol=1e-8 * (1.0 + np.abs(ref_grad[ok]).max()))


@pytest.mark.parametrize("method", ["fpm", "cspm", "sph"])
def test_solver_gradients_of_linear_fields_exact_for_fpm_and_cspm_not_sph(method):
    rng = np.random.default_rng(3)
    side = 16
    g = (np.arange(side) + 0.5) / side
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2) + rng.uniform(-0.2, 0.2, (side**2, 2)) / side
    vol = np.full(len(x), 1.0 / side**2)
    h = np.full(len(x), 1.1 / side)
    f = np.column_stack([2.0 * x[:, 0] - 3.0 * x[:, 1] + 1.0])
    grad, status, *_ = solver_gradients(x, vol, h, f, method, "cubic_spline", None, 0.2)
    err = np.abs(grad[:, 0] - [2.0, -3.0]).max()
    if method == "sph":
        assert err > 1e-3  # not first-order consistent at the boundary (Section 2)
    else:
        assert status.max() == 0 and err < 1e-9


def test_rows_without_operator_get_the_same_weights_and_no_pairs():
    rng = np.random.default_rng(7)
    n = 120
    x, vol = rng.random((n, 2)), np.full(n, 1.0 / n)
    h = np.full(n, 1.8 / np.sqrt(n))
    start, index = _build(x, (SUPPORT + 0.2) * h, np.zeros(2), np.zeros(2), n)

    def weights(operator_rows):
        return solver_weights(x, vol, h, np.zeros(2), start, index, operator_rows=operator_rows)

    full, part = weights(n), weights(80)
    np.testing.assert_array_equal(part.weight, full.weight)  # W_ij ΔV_j everywhere
    np.testing.assert_array_equal(part.end[80:], part.active_start[80:])  # no active pairs past operator_rows
    for i in range(80):
        np.testing.assert_array_equal(part.grad_weight[part.active_start[i]:part.end[i]],
                                      full.grad_weight[full.active_start[i]:full.end[i]])
    assert np.all(part.cond[80:] == 1.0) and np.all(part.status[80:] == 0)


def _pairs_of(p, i):
    return (p.active[p.active_start[i]:p.end[i]], p.grad_weight[p.active_start[i]:p.end[i]],
            p.dw_r[p.active_start[i]:p.end[i]], p.pair_weight[p.active_start[i]:p.end[i]])


def test_compact_pairs_are_the_same_from_any_capacity_and_refit_when_a_chunk_outgrows_its_share():
    """The active pairs stored compactly per chunk (operators._gradient_weights_2d): the first call only
    counts each chunk's pairs (their shares come from the last counts), the second fills them; starting with no
    room or with the whole list's length, each particle gets the same pairs and weights bit for bit. After the
    particles crowd together, the room sized by the last call's counts is too small for some chunk, the kernel
    says so, and a call with the room it asks for gives the weights of a fresh start."""
    rng = np.random.default_rng(12)
    side = 40  # 1600 particles: 7 chunks of fpm_core.parallel.CHUNK
    g = (np.arange(side) + 0.5) / side
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2) + rng.uniform(-0.1, 0.1, (side**2, 2)) / side
    n = len(x)
    vol, h = np.full(n, 1.0 / n), np.full(n, 1.1 / side)
    start, index = _build(x, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), n)
    rows = n - 30  # the last particles weights only (as walls)
    kw = dict(weight_from=rows, operator_rows=rows, dw_r=True, pair_weight=True)
    counted = solver_weights(x, vol, h, np.zeros(2), start, index, **kw)
    whole = solver_weights(x, vol, h, np.zeros(2), start, index, capacity=index.size, **kw)
    assert counted.calls == 2 and whole.calls == 2
    assert counted.chunk_start[-1] < 0.8 * index.size  # compact: the skin's pairs take no room
    np.testing.assert_array_equal(counted.weight[start[rows]:], whole.weight[start[rows]:])  # only these written
    for a in ("cond", "status", "coverage", "chunk_used"):
        np.testing.assert_array_equal(getattr(counted, a), getattr(whole, a))
    for i in range(n):
        for a, b in zip(_pairs_of(counted, i), _pairs_of(whole, i)):
            np.testing.assert_array_equal(a, b)
    # crowd the middle chunks together: more pairs inside the support, the same list
    y = x.copy()
    middle = slice(3 * 256, 4 * 256)
    y[middle] = 0.5 + 0.9 * (x[middle] - 0.5)
    start, index = _build(y, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), n)
    p = counted

    def call():
        return _gradient_weights_2d(y, vol, h, np.zeros(2), start, index, 0, 2, DEFAULT_MAX_CONDITION, rows, rows,
                                    np.empty(index.size), p.chunk_used, p.chunk_start, p.active, p.grad_weight, p.dw_r,
                                    p.pair_weight, p.active_start, p.end, p.cond, p.status, p.coverage)

    capacity = p.active.size
    assert not call()
    assert p.chunk_start[-1] > capacity
    room = int(p.chunk_start[-1])
    p.active, p.grad_weight, p.dw_r, p.pair_weight = np.empty(room, np.int32), np.empty((room, 2)), np.empty(room), \
        np.empty(room)
    assert call()
    fresh = solver_weights(y, vol, h, np.zeros(2), start, index, **kw)
    for i in range(n):
        for a, b in zip(_pairs_of(p, i), _pairs_of(fresh, i)):
            np.testing.assert_array_equal(a, b)
