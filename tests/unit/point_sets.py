"""Point sets shared by the operator tests and the operator benchmark."""

import numpy as np


def grid(n: int, dim: int = 2) -> tuple[np.ndarray, np.ndarray, float]:
    """Cell centres of an n^dim grid on the unit cube: positions, volumes, spacing."""
    dx = 1.0 / n
    axes = [(np.arange(n) + 0.5) * dx] * dim
    x = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    return x, np.full(len(x), dx**dim), dx


def perturbed(n: int, fraction: float, rng, dim: int = 2):
    """The grid with every coordinate moved by up to ±fraction·dx (uniform)."""
    x, vol, dx = grid(n, dim)
    return x + rng.uniform(-fraction, fraction, x.shape) * dx, vol, dx


def random_points(count: int, rng, dim: int = 2):
    """Uniform random points in the unit cube, volume 1/count each, nominal spacing count^(-1/d)."""
    return rng.random((count, dim)), np.full(count, 1.0 / count), count ** (-1.0 / dim)
