"""The solver's per-step gradient kernels (2D, Verlet list with skin) against the dense reference."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fpm_core import naive
from fpm_core.kernels import SUPPORT, kernel_id
from fpm_core.neighbours import Box, _build
from fpm_core.operators import DEFAULT_MAX_CONDITION, _gradient_at, _gradient_weights_2d, method_id


def solver_gradients(x, vol, h, f, method, kernel, periodic, skin):
    """Gradients of f the way the solver forms them: weights on a list of radius (2 + skin) h."""
    n = len(x)
    box = Box.from_periodic(periodic, 2)
    x = box.wrap(x)
    start, index = _build(x, (SUPPORT + skin) * h, box.lo, box.length, n)
    p = index.size
    weight, active, grad_weight = np.empty(p), np.empty(p, np.int32), np.empty((p, 2))
    end, cond, status, coverage = np.empty(n, np.int64), np.empty(n), np.empty(n, np.int8), np.empty(n)
    _gradient_weights_2d(x, vol, h, box.length, start, index, kernel_id(kernel), method_id(method),
                         DEFAULT_MAX_CONDITION, 0, n, weight, active, grad_weight, np.empty(0), np.empty(0), end, cond, status,
                         coverage)
    grad = np.empty((n, f.shape[1], 2))
    for i in range(n):
        _gradient_at(i, f, start, end, active, grad_weight, grad)
    return grad, status, start, end, index, weight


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
    grad, status, start, end, index, weight = solver_gradients(x, vol, h, f, method, kernel, periodic, skin)
    d = naive.displacements(x, periodic)
    r = np.linalg.norm(d, axis=2)
    np.fill_diagonal(r, np.inf)
    inside = r < SUPPORT * h[:, None]
    assert np.array_equal(end - start[:-1], inside.sum(axis=1))  # the skin pairs are dropped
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
    p = index.size

    def weights(operator_rows):
        out = [np.empty(p), np.zeros(p, np.int32), np.zeros((p, 2)), np.empty(0), np.empty(0), np.empty(n, np.int64),
               np.ones(n), np.zeros(n, np.int8), np.ones(n)]
        _gradient_weights_2d(x, vol, h, np.zeros(2), start, index, 0, 2, DEFAULT_MAX_CONDITION, 0, operator_rows,
                             *out)
        return out

    full, part = weights(n), weights(80)
    np.testing.assert_array_equal(part[0], full[0])  # W_ij ΔV_j everywhere
    np.testing.assert_array_equal(part[5][80:], start[80:-1])  # no active pairs past operator_rows
    np.testing.assert_array_equal(part[2][: start[80]], full[2][: start[80]])
    assert np.all(part[6][80:] == 1.0) and np.all(part[7][80:] == 0)
