"""The direct quadratic-fit Laplacian behind discretisation.viscous_blend.

The nested viscous operator of Eq. 21 (gradient of a gradient) has a zero symbol at k dx = π,
so the paper's scheme does not damp grid-scale zig-zag modes. The direct Laplacian is exact on
every quadratic field (so Poiseuille and Couette flows are untouched) and sees the zig-zag.
"""

import numpy as np
import pytest

from fpm_core import approximate, naive
from fpm_core.kernels import SUPPORT, kernel_id
from fpm_core.neighbours import _build
from fpm_core.operators import _laplacian_weights

from .point_sets import grid, perturbed, random_points


def laplacian(x, vol, h, f):
    """Σ_j λ_ij (f_j − f_i) with the Numba weights."""
    n = len(x)
    hh = np.full(n, h)
    start, index = _build(x, SUPPORT * hh, np.zeros(2), np.zeros(2), n)
    w = np.empty(index.size)
    _laplacian_weights(x, vol, hh, np.zeros(2), start, start[1:], index, kernel_id("cubic_spline"), n, w)
    owner = np.repeat(np.arange(n), np.diff(start))
    return np.bincount(owner, w * (f[index] - f[owner]), minlength=n)


@pytest.mark.parametrize("points", ["regular", "perturbed_25pct", "random"])
def test_laplacian_of_quadratics_is_exact_everywhere(points, rng):
    x, vol, dx = {"regular": lambda: grid(20), "perturbed_25pct": lambda: perturbed(20, 0.25, rng),
                  "random": lambda: random_points(400, rng)}[points]()
    c = rng.normal(size=6)
    f = c[0] + c[1] * x[:, 0] + c[2] * x[:, 1] + c[3] * x[:, 0] ** 2 + c[4] * x[:, 0] * x[:, 1] + c[5] * x[:, 1] ** 2
    h = (1.5 if points == "random" else 1.3) * dx
    exact = 2.0 * (c[3] + c[5])
    np.testing.assert_allclose(laplacian(x, vol, h, f), exact, atol=1e-7 * np.abs(c).max())


def test_agrees_with_the_dense_reference(rng):
    x, vol, dx = perturbed(16, 0.25, rng)
    f = np.sin(4.0 * x[:, 0]) * np.cos(3.0 * x[:, 1])
    ref = naive.quadratic_laplacian(x, vol, f, 1.3 * dx)
    np.testing.assert_allclose(laplacian(x, vol, 1.3 * dx, f), ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


@pytest.mark.parametrize("mode", ["along_x", "checkerboard"])
def test_grid_scale_zig_zag_is_seen_where_the_nested_operator_is_blind(mode):
    x, vol, dx = grid(24)
    i, j = np.round(x / dx - 0.5).astype(int).T
    zig = (-1.0) ** i if mode == "along_x" else (-1.0) ** (i + j)
    inner = (np.abs(x - 0.5) < 0.5 - 3 * dx).all(axis=1)
    direct = laplacian(x, vol, 1.1 * dx, zig)
    _, grad, _ = approximate(x, vol, zig, 1.1 * dx, method="fpm")
    _, grad2, _ = approximate(x, vol, grad, 1.1 * dx, method="fpm")
    nested = grad2[:, 0, 0] + grad2[:, 1, 1]
    # measured (h = 1.1 dx): direct −3.76/dx² along x, −1.88/dx² on the checkerboard (a 3-point
    # stencil would give −4/dx² per axis); nested ≈ 1e-4/dx², i.e. blind to the mode
    assert np.all(direct[inner] * zig[inner] < -1.5 / dx**2), (direct * zig)[inner].max() * dx**2
    assert np.abs(nested[inner]).max() < 1e-3 / dx**2
