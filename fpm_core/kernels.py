"""Smoothing kernels W(r, h) and dW/dr — the FPM basis functions of Section 5.

Every kernel here has compact support r < 2h (Wendland's in the 2h convention: their
radius H = 2h). FPM uses W and its gradient as basis functions
(the paper's choice); the operators take the kernel by name so the basis stays open.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

KERNELS = {"cubic_spline": 0, "wendland_c2": 1, "wendland_c4": 2}
SUPPORT = 2.0
"""Support radius in units of h (κ of Section 2.1) for every kernel here."""


@njit(cache=True, inline="always")
def _normalisation(kernel: int, dim: int, h: float) -> float:
    if kernel == 0:  # cubic spline, Eq. 29
        if dim == 1:
            return 1.0 / h
        if dim == 2:
            return 15.0 / (7.0 * math.pi * h * h)
        return 3.0 / (2.0 * math.pi * h * h * h)
    if kernel == 2:  # Wendland C4 (Wendland 1995; Dehnen & Aly 2012, Table 1, with H = 2h)
        if dim == 1:
            return 3.0 / (4.0 * h)
        if dim == 2:
            return 9.0 / (4.0 * math.pi * h * h)
        return 495.0 / (256.0 * math.pi * h * h * h)
    if dim == 1:  # Wendland C2 (Wendland 1995), support 2h
        return 5.0 / (8.0 * h)
    if dim == 2:
        return 7.0 / (4.0 * math.pi * h * h)
    return 21.0 / (16.0 * math.pi * h * h * h)


@njit(cache=True, inline="always")
def _w(kernel: int, dim: int, r: float, h: float) -> float:
    q = r / h
    if q >= 2.0:
        return 0.0
    a = _normalisation(kernel, dim, h)
    if kernel == 0:
        if q < 1.0:
            return a * (2.0 / 3.0 - q * q + 0.5 * q * q * q)
        t = 2.0 - q
        return a * t * t * t / 6.0
    t = 1.0 - 0.5 * q
    if kernel == 2:
        if dim == 1:
            return a * t**5 * (1.0 + 2.5 * q + 2.0 * q * q)
        return a * t**6 * (1.0 + 3.0 * q + 35.0 / 12.0 * q * q)
    if dim == 1:
        return a * t * t * t * (1.5 * q + 1.0)
    return a * t * t * t * t * (2.0 * q + 1.0)


@njit(cache=True, inline="always")
def _dw_dr(kernel: int, dim: int, r: float, h: float) -> float:
    q = r / h
    if q >= 2.0:
        return 0.0
    a = _normalisation(kernel, dim, h) / h
    if kernel == 0:
        if q < 1.0:
            return a * (-2.0 * q + 1.5 * q * q)
        t = 2.0 - q
        return -0.5 * a * t * t
    t = 1.0 - 0.5 * q
    if kernel == 2:
        if dim == 1:
            return -3.5 * a * q * t**4 * (1.0 + 2.0 * q)
        return -14.0 / 3.0 * a * q * t**5 * (1.0 + 2.5 * q)
    if dim == 1:
        return -3.0 * a * q * t * t
    return -5.0 * a * q * t * t * t


@njit(cache=True, inline="always")
def _w_and_dw(kernel: int, dim: int, q: float, a: float, inv_h: float):
    """(W, dW/dr) at q = r/h with a = _normalisation(kernel, dim, h): one evaluation for both."""
    if q >= 2.0:
        return 0.0, 0.0
    if kernel == 0:
        if q < 1.0:
            return a * (2.0 / 3.0 - q * q + 0.5 * q * q * q), a * inv_h * (-2.0 * q + 1.5 * q * q)
        t = 2.0 - q
        return a * t * t * t / 6.0, -0.5 * a * inv_h * t * t
    t = 1.0 - 0.5 * q
    if kernel == 2:
        if dim == 1:
            return a * t**5 * (1.0 + 2.5 * q + 2.0 * q * q), -3.5 * a * inv_h * q * t**4 * (1.0 + 2.0 * q)
        return (a * t**6 * (1.0 + 3.0 * q + 35.0 / 12.0 * q * q),
                -14.0 / 3.0 * a * inv_h * q * t**5 * (1.0 + 2.5 * q))
    if dim == 1:
        return a * t * t * t * (1.5 * q + 1.0), -3.0 * a * inv_h * q * t * t
    return a * t * t * t * t * (2.0 * q + 1.0), -5.0 * a * inv_h * q * t * t * t


@njit(cache=True)
def _w_array(kernel, dim, r, h):
    out = np.empty(r.shape[0])
    for i in range(r.shape[0]):
        out[i] = _w(kernel, dim, r[i], h[i])
    return out


@njit(cache=True)
def _dw_dr_array(kernel, dim, r, h):
    out = np.empty(r.shape[0])
    for i in range(r.shape[0]):
        out[i] = _dw_dr(kernel, dim, r[i], h[i])
    return out


def kernel_id(kernel: str) -> int:
    try:
        return KERNELS[kernel]
    except KeyError:
        raise ValueError(f"unknown kernel {kernel!r}; choose one of {sorted(KERNELS)}") from None


def _checked(r, h, dim):
    if dim not in (1, 2, 3):
        raise ValueError(f"dim must be 1, 2 or 3, got {dim}")
    r = np.atleast_1d(np.asarray(r, dtype=np.float64))
    h = np.broadcast_to(np.asarray(h, dtype=np.float64), r.shape)
    if np.any(h <= 0):
        raise ValueError("smoothing length h must be positive")
    if np.any(r < 0):
        raise ValueError("distances r must be non-negative")
    return r, h


def kernel_value(r, h, dim: int, kernel: str = "cubic_spline") -> np.ndarray:
    """W(r, h) in 1/m^dim for distances r (m) and smoothing length h (m)."""
    r, h = _checked(r, h, dim)
    flat = _w_array(kernel_id(kernel), dim, r.ravel(), np.ascontiguousarray(h).ravel())
    return flat.reshape(r.shape)


def kernel_derivative(r, h, dim: int, kernel: str = "cubic_spline") -> np.ndarray:
    """dW/dr in 1/m^(dim+1); the gradient is dW/dr · (x_i − x_j)/r."""
    r, h = _checked(r, h, dim)
    flat = _dw_dr_array(kernel_id(kernel), dim, r.ravel(), np.ascontiguousarray(h).ravel())
    return flat.reshape(r.shape)
