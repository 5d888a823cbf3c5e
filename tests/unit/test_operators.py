"""The approximation operators of Section 2: the paper's consistency claims, measured.

- FPM (Eq. 10) reproduces linear fields to round-off, boundary included, on any point set.
- Convergence under refinement: FPM value error O(dx²) everywhere (the claim of Section 2.2,
  point 2); CSPM O(dx); SPH (Eqs. 13–14) not even zeroth-order consistent near a boundary or
  on disordered particles.
- The Numba operators agree with the dense reference in fpm_core.naive.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fpm_core import approximate, local_operators, naive
from fpm_core.operators import CSPM_FALLBACK, SHEPARD_FALLBACK

from .point_sets import grid, perturbed, random_points


def smooth(x):
    return np.sin(2.0 * x[:, 0] + 1.0) * np.cos(3.0 * x[:, 1])


def linear_fields(x, rng, k=3, axes=None):
    axes = range(x.shape[1]) if axes is None else axes
    coeff = rng.normal(size=(k, x.shape[1]))
    mask = np.zeros(x.shape[1])
    mask[list(axes)] = 1.0
    coeff *= mask
    offset = rng.normal(size=k) * 10.0
    return offset + x @ coeff.T, coeff


POINT_SETS = {
    "regular": lambda rng: grid(20),
    "perturbed_25pct": lambda rng: perturbed(20, 0.25, rng),
    "random": lambda rng: random_points(400, rng),
}


@pytest.mark.parametrize("points", POINT_SETS)
def test_fpm_reproduces_linear_fields_everywhere(points, rng):
    x, vol, dx = POINT_SETS[points](rng)
    h = (1.6 if points == "random" else 1.1) * dx
    f, coeff = linear_fields(x, rng)
    ops = local_operators(x, vol, h, method="fpm")
    value, grad = ops.apply(f)
    scale = f.max(axis=0) - f.min(axis=0)
    assert ops.fallback_count == 0
    assert np.max(np.abs(value - f) / scale) <= 1e-10
    assert np.max(np.abs(grad - coeff[None]) * dx / scale[:, None]) <= 1e-10


@pytest.mark.parametrize("dim", [1, 3])
def test_fpm_reproduces_linear_fields_in_1d_and_3d(dim, rng):
    x, vol, dx = perturbed(8 if dim == 3 else 50, 0.25, rng, dim=dim)
    f, coeff = linear_fields(x, rng)
    value, grad, _ = approximate(x, vol, f, 1.2 * dx)
    scale = f.max(axis=0) - f.min(axis=0)
    assert np.max(np.abs(value - f) / scale) <= 1e-10
    assert np.max(np.abs(grad - coeff[None]) * dx / scale[:, None]) <= 1e-10


@pytest.mark.parametrize("points", POINT_SETS)
def test_fpm_reproduces_linear_fields_with_periodic_axis(points, rng):
    # x is periodic on [0, 1): a field linear in y (constant in x) across the seam
    x, vol, dx = POINT_SETS[points](rng)
    h = (1.6 if points == "random" else 1.1) * dx
    f, coeff = linear_fields(x, rng, axes=[1])
    value, grad, _ = approximate(x, vol, f, h, periodic=[(0.0, 1.0), None])
    scale = f.max(axis=0) - f.min(axis=0)
    assert np.max(np.abs(value - f) / scale) <= 1e-10
    assert np.max(np.abs(grad - coeff[None]) * dx / scale[:, None]) <= 1e-10


def _max_errors(method, make, sizes=(10, 20, 40, 80)):
    total, interior = [], []
    for n in sizes:
        x, vol, dx = make(n)
        value, _, _ = approximate(x, vol, smooth(x), 1.1 * dx, method=method)
        err = np.abs(value - smooth(x))
        inner = np.all((x > 0.25) & (x < 0.75), axis=1)
        total.append(err.max())
        interior.append(err[inner].max())
    return np.array(total), np.array(interior)


def _orders(err):
    return np.log2(err[:-1] / err[1:])


@pytest.mark.parametrize("disorder", [0.0, 0.25])
def test_fpm_value_converges_at_second_order_including_boundary(disorder):
    rng = np.random.default_rng(7)
    total, _ = _max_errors("fpm", lambda n: perturbed(n, disorder, rng))
    # measured: 1.87, 1.97, 1.99 (regular); 1.82, 1.92, 1.89 (±25 %)
    assert np.all(_orders(total) > 1.75), _orders(total)
    assert total[-1] < 1e-3


def test_cspm_value_converges_at_first_order():
    total, _ = _max_errors("cspm", grid)
    assert np.all(_orders(total)[1:] > 0.85), _orders(total)  # measured 0.81, 0.94, 0.98
    assert np.all(_orders(total) < 1.3)


def test_sph_is_not_consistent_at_boundary_or_on_disordered_particles():
    total, _ = _max_errors("sph", grid)
    # the truncated kernel at the boundary: the error stays ~0.29 of the field's range
    assert total[-1] > 0.2 and total[-1] > 0.9 * total[0], total
    rng = np.random.default_rng(7)
    _, interior = _max_errors("sph", lambda n: perturbed(n, 0.25, rng))
    # interior particles, ±25 % disorder: Σ W ΔV ≠ 1 does not improve with dx
    assert interior[-1] > 0.5 * interior[1], interior


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(30, 150),
    method=st.sampled_from(["fpm", "cspm", "sph"]),
    kernel=st.sampled_from(["cubic_spline", "wendland_c2"]),
    periodic_x=st.booleans(),
    k=st.integers(1, 3),
)
def test_fast_operators_match_dense_reference(seed, n, method, kernel, periodic_x, k):
    rng = np.random.default_rng(seed)
    x = rng.random((n, 2))
    vol = rng.uniform(0.5, 1.5, n) / n
    h = min(rng.uniform(1.5, 2.5) / np.sqrt(n), 0.2) * rng.uniform(0.9, 1.1, n)
    f = rng.normal(size=(n, k))
    periodic = [(0.0, 1.0), None] if periodic_x else None
    ops = local_operators(x, vol, h, method, kernel, periodic)
    value, grad = ops.apply(f)
    ok = ops.status == 0  # the dense reference has no fallback
    ref_value, ref_grad = naive.approximate(x[:], vol, f, h, method, kernel, periodic)
    scale = 1.0 + np.abs(ref_value[ok]).max()
    assert np.allclose(value[ok], ref_value[ok], rtol=1e-9, atol=1e-9 * scale)
    assert np.allclose(grad[ok], ref_grad[ok], rtol=1e-8, atol=1e-8 * (1.0 + np.abs(ref_grad[ok]).max()))


def test_singular_local_matrices_fall_back_and_stay_finite():
    # an isolated particle, a pair, and a straight line of particles in 2D
    isolated = np.array([[0.0, 0.0], [10.0, 10.0], [10.1, 10.0]])
    line = np.column_stack([np.linspace(0, 1, 11), np.zeros(11)])
    for x in (isolated, line):
        f = np.column_stack([1.0 + x[:, 0], 2.0 - x[:, 0]])
        ops = local_operators(x, 0.01, 0.1, method="fpm")
        value, grad = ops.apply(f)
        assert np.all(np.isfinite(value)) and np.all(np.isfinite(grad))
        assert np.all(ops.status == SHEPARD_FALLBACK)
        assert ops.fallback_count == len(x)
    # isolated particle: keeps its own value, zero gradient
    assert value.shape == (11, 2)
    ops = local_operators(isolated, 0.01, 0.1)
    value, grad = ops.apply(np.array([5.0, 1.0, 2.0]))
    assert value[0] == 5.0 and np.all(grad[0] == 0.0)


def test_fallback_to_cspm_above_condition_threshold(rng):
    # a threshold below FPM's condition (~10 on a grid) forces the CSPM fallback; CSPM still
    # reproduces linear gradients exactly, and the reported condition is the matrix inverted
    x, vol, dx = perturbed(12, 0.25, rng)
    f, coeff = linear_fields(x, rng, k=1)
    strict = local_operators(x, vol, 1.1 * dx, method="fpm", max_condition=2.0)
    loose = local_operators(x, vol, 1.1 * dx, method="fpm")
    assert np.all(strict.status[loose.condition > 2.0] >= CSPM_FALLBACK)
    assert np.all(strict.status[loose.condition <= 2.0] == 0)
    cspm = strict.status == CSPM_FALLBACK
    assert cspm.sum() > 0
    assert np.all(strict.condition[strict.status < SHEPARD_FALLBACK] <= 2.0)
    _, grad = strict.apply(f[:, 0])
    np.testing.assert_allclose(grad[cspm], np.broadcast_to(coeff[0], grad[cspm].shape), rtol=1e-9, atol=1e-9)


def test_shapes_and_bad_input(rng):
    x, vol, dx = grid(6)
    v, g, c = approximate(x, vol, x[:, 0], 1.1 * dx)
    assert v.shape == (36,) and g.shape == (36, 2) and c.shape == (36,)
    v, g, c = approximate(x, vol, np.ones((36, 4)), 1.1 * dx, method="sph")
    assert v.shape == (36, 4) and g.shape == (36, 4, 2) and np.all(c == 1.0)
    with pytest.raises(ValueError, match="field must have shape"):
        approximate(x, vol, np.ones(5), 1.1 * dx)
    with pytest.raises(ValueError, match="volume"):
        approximate(x, -vol, x[:, 0], 1.1 * dx)
    with pytest.raises(ValueError, match="unknown method"):
        approximate(x, vol, x[:, 0], 1.1 * dx, method="mls")
    with pytest.raises(ValueError, match="NaN"):
        approximate(x, vol, np.full(36, np.nan), 1.1 * dx)


def _jittered_square(n, rng, jitter=0.3):
    """n × n particles of the unit square, each moved up to ±jitter·dx: moving particles' disorder."""
    dx = 1.0 / n
    g = (np.arange(n) + 0.5) * dx
    x = np.array([(a, b) for a in g for b in g]) + rng.uniform(-jitter, jitter, (n * n, 2)) * dx
    return x, dx


def test_probe_interpolates_disordered_particles_to_the_cavity_centrelines():
    """operators.probe, as validation.cavity_profiles uses it on moving particles: exact for a linear field on
    disordered particles (FPM's first-order consistency), and second order for a smooth one (error 32 → 64
    across falls by more than 3×; the bound 3 allows for the random disorder)."""
    from fpm_core.operators import probe

    rng = np.random.default_rng(21)
    c = np.linspace(0.02, 0.98, 25)
    points = np.vstack([np.column_stack([np.full_like(c, 0.5), c]), np.column_stack([c, np.full_like(c, 0.5)])])
    errors = []
    for n in (32, 64):
        x, dx = _jittered_square(n, rng)
        vol = np.full(len(x), dx * dx)
        linear, _ = probe(x, vol, 0.3 + 2.0 * x[:, 0] - 1.5 * x[:, 1], 1.1 * dx, points)
        np.testing.assert_allclose(linear, 0.3 + 2.0 * points[:, 0] - 1.5 * points[:, 1], atol=1e-10)
        smooth, _ = probe(x, vol, np.sin(np.pi * x[:, 0]) * np.cos(np.pi * x[:, 1]), 1.1 * dx, points)
        errors.append(np.abs(smooth - np.sin(np.pi * points[:, 0]) * np.cos(np.pi * points[:, 1])).max())
    assert errors[0] < 0.02 and errors[0] / errors[1] > 3.0, errors
