"""Kernels of Section 5 (Eq. 29), Wendland C2 and C4: normalisation, gradient, support."""

import math

import numpy as np
import pytest

from fpm_core import naive
from fpm_core.kernels import KERNELS as KERNEL_IDS
from fpm_core.kernels import _normalisation, _w_and_dw, kernel_derivative, kernel_value

KERNELS = ["cubic_spline", "wendland_c2", "wendland_c4"]


def _integral(kernel: str, dim: int, h: float) -> float:
    r = np.linspace(0.0, 2.0 * h, 20001)
    w = kernel_value(r, h, dim, kernel)
    shell = {1: 2.0, 2: 2.0 * math.pi * r, 3: 4.0 * math.pi * r**2}[dim]
    return float(np.trapezoid(w * shell, r))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel_integrates_to_one(kernel, dim):
    assert _integral(kernel, dim, h=0.37) == pytest.approx(1.0, abs=1e-6)


def test_cubic_spline_matches_eq29_in_2d():
    h = 0.5
    alpha = 15.0 / (7.0 * math.pi * h**2)
    r = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 1.5])
    q = r / h
    expected = alpha * np.where(q < 1, 2 / 3 - q**2 + 0.5 * q**3, np.where(q < 2, (2 - q) ** 3 / 6, 0.0))
    np.testing.assert_allclose(kernel_value(r, h, 2), expected, rtol=1e-14)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_derivative_matches_finite_difference(kernel, dim):
    h, eps = 0.8, 1e-6
    r = np.linspace(0.01, 1.99, 97) * h
    fd = (kernel_value(r + eps, h, dim, kernel) - kernel_value(r - eps, h, dim, kernel)) / (2 * eps)
    np.testing.assert_allclose(kernel_derivative(r, h, dim, kernel), fd, rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize("kernel", KERNELS)
def test_compact_support_and_continuity(kernel):
    h = 1.0
    assert kernel_value([2.0, 2.5], h, 2, kernel).tolist() == [0.0, 0.0]
    near = kernel_value([2.0 - 1e-9], h, 2, kernel)[0]
    assert abs(near) < 1e-12
    left, right = kernel_value([1.0 - 1e-9, 1.0 + 1e-9], h, 2, kernel)
    assert left == pytest.approx(right, abs=1e-8)


@pytest.mark.parametrize("kernel", KERNELS)
def test_gradient_first_moment_is_minus_one_in_2d(kernel):
    """∫ x ∂W/∂x d²x = −∫ W d²x = −1 (integration by parts, compact support): π ∫ W'(r) r² dr = −1."""
    h = 0.37
    r = np.linspace(0.0, 2.0 * h, 20001)
    assert math.pi * np.trapezoid(kernel_derivative(r, h, 2, kernel) * r**2, r) == pytest.approx(-1.0, abs=1e-6)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_wendland_c4_matches_dehnen_and_aly_s_form(dim):
    """The fast Wendland C4 (kernels.py, in q = r/h) against naive.wendland_c4 (Dehnen & Aly 2012, x = r/2h)."""
    h = 0.6
    r = np.linspace(0.0, 2.5 * h, 301)
    w, dw = naive.wendland_c4(r, h, dim)
    assert w[0] > 0.0 and w[-1] == 0.0
    np.testing.assert_allclose(kernel_value(r, h, dim, "wendland_c4"), w, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(kernel_derivative(r, h, dim, "wendland_c4"), dw, rtol=1e-12, atol=1e-13)
    # the fused evaluation the pair loops use
    a = _normalisation(KERNEL_IDS["wendland_c4"], dim, h)
    fused = np.array([_w_and_dw(KERNEL_IDS["wendland_c4"], dim, q, a, 1.0 / h) for q in r / h])
    np.testing.assert_allclose(fused, np.column_stack([w, dw]), rtol=1e-12, atol=1e-13)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="h must be positive"):
        kernel_value([0.1], 0.0, 2)
    with pytest.raises(ValueError, match="unknown kernel"):
        kernel_value([0.1], 1.0, 2, "gauss")
    with pytest.raises(ValueError, match="dim"):
        kernel_value([0.1], 1.0, 4)
