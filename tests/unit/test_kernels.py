"""Kernels of Section 5 (Eq. 29) and Wendland C2: normalisation, gradient, support."""

import math

import numpy as np
import pytest

from fpm_core.kernels import kernel_derivative, kernel_value

KERNELS = ["cubic_spline", "wendland_c2"]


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


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="h must be positive"):
        kernel_value([0.1], 0.0, 2)
    with pytest.raises(ValueError, match="unknown kernel"):
        kernel_value([0.1], 1.0, 2, "gauss")
    with pytest.raises(ValueError, match="dim"):
        kernel_value([0.1], 1.0, 4)
