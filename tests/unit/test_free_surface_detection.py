"""Free-surface detection (coverage < threshold, Marrone et al. 2010, their umbrella scan, and the test
for air connected to the outside, ``connected_air``) on scenes built by hand, where the true surface is
known: a calm layer on a wall floor, a disc, a lattice with a void, a perturbed layer, a bubble, a
lidded tank and a drop. A particle has a full kernel support when every point within 2h of it is
inside the fluid (or the wall); such a particle must not be flagged (it would get p = 0: a hole in
the bulk), and the outermost particles must be. h = 1.3 dx and the threshold 0.65 are the
free-surface presets' (presets.free_surface_case).
"""

import numpy as np
import pytest

from fpm_core import naive, physics
from fpm_core.kernels import SUPPORT
from fpm_core.neighbours import _build
from fpm_core.operators import method_id
from fpm_core.presets import H_OVER_DX_FREE_SURFACE

from .pair_weights import solver_weights

THRESHOLD = 0.65  # presets.free_surface_case
H = H_OVER_DX_FREE_SURFACE  # dx = 1


def _detect(x, fluid, scan=False, air=False):
    """The solver's flags for the first ``fluid`` rows of x (unit volumes): coverage, then the scan and
    the connected-air test if asked (in the solver's order)."""
    n = len(x)
    h, vol = np.full(n, H), np.ones(n)
    start, index = _build(x, (SUPPORT + 0.3) * h, np.zeros(2), np.zeros(2), fluid)
    coverage = solver_weights(x, vol, h, np.zeros(2), start, index, method=method_id("fpm"), weight_from=n,
                              operator_rows=fluid).coverage
    surface = coverage[:fluid] < THRESHOLD
    if scan:
        physics.free_surface_scan(x, np.zeros(2), start, index, vol, h, 0, coverage[:fluid] < 0.2, fluid, surface)
    if air:
        physics.connected_air_surface(x, 1.0, H, fluid, _support(x, fluid, start, index) >= physics.FULL_SUPPORT,
                                      surface)
    return surface


def _support(x, fluid, start, index):
    """Σ_j W_ij ΔV_j⁰ (unit volumes, self and walls included) of the first ``fluid`` rows of x."""
    out = np.empty(fluid)
    n = len(x)
    physics.number_density(x, np.zeros(2), start, index, np.ones(n), np.full(n, H), 0, np.zeros(fluid, dtype=bool),
                           fluid, out)
    return out


def _layer(nx=30, ny=10, jitter=0.0, seed=0):
    """A lattice layer nx × ny on a floor and between side walls of three rows of wall particles (as the
    presets build them); returns (x, fluid count, lattice row of each fluid particle)."""
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    fluid = np.column_stack([i.ravel() + 0.5, j.ravel() + 0.5])
    row = j.ravel()
    fluid = fluid + rng.uniform(-jitter, jitter, fluid.shape)
    fluid[:, 1] = np.maximum(fluid[:, 1], 0.1)
    floor = [(a + 0.5, -(r + 0.5)) for r in range(3) for a in range(-3, nx + 3)]
    sides = [(s, b + 0.5) for r in range(3) for s in (-(r + 0.5), nx + r + 0.5) for b in range(ny + 3)]
    return np.vstack([fluid, floor, sides]), len(fluid), row


@pytest.mark.parametrize("scan, air", [(False, False), (True, False), (False, True)])
def test_a_calm_layer_flags_its_top_row_only(scan, air):
    x, nf, row = _layer()
    surface = _detect(x, nf, scan, air)
    np.testing.assert_array_equal(surface, row == row.max())  # the walls complete the bed's and sides' supports


@pytest.mark.parametrize("scan, air", [(False, False), (True, False), (False, True)])
def test_a_disc_flags_its_rim_and_nothing_with_a_full_support(scan, air):
    radius = 10.0
    i, j = np.meshgrid(np.arange(-10, 10) + 0.5, np.arange(-10, 10) + 0.5, indexing="ij")
    x = np.column_stack([i.ravel(), j.ravel()])
    x = x[np.hypot(*x.T) < radius]
    r = np.hypot(*x.T)
    surface = _detect(x, len(x), scan, air)
    assert np.all(surface[r > radius - 0.5])  # the outermost particles (every direction they face is dry)
    assert not surface[r < radius - SUPPORT * H].any()  # full support
    assert not surface[r < radius - 1.0].any()  # nothing deeper than the stair-stepped rim


@pytest.mark.parametrize("air", [False, True])
def test_a_one_particle_void_is_not_a_surface(air):
    n = 14
    i, j = np.meshgrid(np.arange(n) + 0.5, np.arange(n) + 0.5, indexing="ij")
    x = np.column_stack([i.ravel(), j.ravel()])
    x = x[np.hypot(x[:, 0] - 6.5, x[:, 1] - 6.5) > 0.1]
    ring = np.isclose(x, 0.5).any(axis=1) | np.isclose(x, n - 0.5).any(axis=1)
    np.testing.assert_array_equal(_detect(x, len(x), air=air), ring)


@pytest.mark.parametrize("air", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_perturbed_layer_coverage_holds_to_a_quarter_spacing(seed, air):
    # ±0.25 dx: the interior's smallest coverage is ≈ 0.72 (measured), above the threshold
    x, nf, row = _layer(jitter=0.25, seed=seed)
    surface = _detect(x, nf, air=air)
    assert not surface[row < row.max() - 1].any()
    assert surface[row == row.max()].mean() >= 0.9


def test_a_strongly_perturbed_layer_coverage_alone_makes_holes_the_scan_clears_them():
    # ±0.4 dx (particles as disordered as after the dam break's impact): coverage alone flags particles
    # with a full support (p = 0 holes in the bulk, measured 1 and 5 of them for seeds 0 and 2); the
    # umbrella scan clears every one and keeps most of the top row (a top particle sitting below its
    # neighbours has them in its umbrella)
    holes = 0
    for seed in (0, 2):
        x, nf, row = _layer(jitter=0.4, seed=seed)
        full = row < row.max() - SUPPORT * H  # ≥ 2h below the top row
        holes += int(_detect(x, nf)[full].sum())
        scanned = _detect(x, nf, scan=True)
        assert not scanned[row < row.max() - 1].any()
        assert scanned[row == row.max()].mean() >= 0.85
    assert holes > 0


def test_a_strongly_perturbed_layer_connected_air_clears_the_full_supports_and_keeps_the_top_row():
    # the ±0.4 dx layers of the test above: coverage alone flags 1 / 2 / 6 particles more than a row
    # below the top; connected_air clears every one with a full support (Σ W ΔV⁰ ≥ 0.95) and leaves
    # the 1 / 0 / 2 whose support is short (Σ 0.94, 0.95, 0.87: jitter voids, measured), and keeps
    # every top-row flag (93 / 97 / 93 % of the top row, as coverage alone)
    left = cleared = 0
    for seed in (0, 1, 2):
        x, nf, row = _layer(jitter=0.4, seed=seed)
        n = len(x)
        start, index = _build(x, (SUPPORT + 0.3) * np.full(n, H), np.zeros(2), np.zeros(2), nf)
        full = _support(x, nf, start, index) >= physics.FULL_SUPPORT
        coverage = _detect(x, nf)
        air = _detect(x, nf, air=True)
        deep = row < row.max() - 1
        assert not (air & deep & full).any()
        cleared += int((coverage & deep & full).sum())
        left += int((air & deep).sum())
        np.testing.assert_array_equal(air[row == row.max()], coverage[row == row.max()])
    assert left == 3 and cleared == 6


def _lattice_with_hole(radius, n=30):
    i, j = np.meshgrid(np.arange(n) + 0.5, np.arange(n) + 0.5, indexing="ij")
    x = np.column_stack([i.ravel(), j.ravel()])
    r = np.hypot(x[:, 0] - n / 2, x[:, 1] - n / 2)
    keep = r > radius
    return x[keep], r[keep]


def test_a_bubble_wider_than_the_support_has_a_surface():
    # a hole of radius 6 dx (wider than 2h = 2.6 dx on each side): its rim is a free surface
    x, r = _lattice_with_hole(6.0)
    surface = _detect(x, len(x), air=True)
    rim = r < 6.5
    assert surface[rim].all()
    np.testing.assert_array_equal(surface[r < 10.0], _detect(x, len(x))[r < 10.0])


def test_a_lidded_tank_flags_the_top_row_the_air_is_a_void_wider_than_the_support():
    # the calm layer under a lid of wall particles 10 dx above the water: no way out to the
    # bounding box, but the air gap is a void wider than the kernel support
    x, nf, row = _layer()
    lid = [(a + 0.5, 20.0 + r) for r in range(3) for a in range(-3, 33)]
    x = np.vstack([x, lid])
    np.testing.assert_array_equal(_detect(x, nf, air=True), row == row.max())


def test_a_drop_thrown_off_a_layer_stays_a_surface():
    x, nf, row = _layer()
    drop = np.array([[15.0, 14.0], [15.8, 14.3]])
    x = np.vstack([x[:nf], drop, x[nf:]])
    surface = _detect(x, nf + 2, air=True)
    assert surface[nf:].all()
    np.testing.assert_array_equal(surface[:nf], _detect(x, nf + 2)[:nf])


@pytest.mark.parametrize("seed", [0, 1])
def test_connected_air_agrees_with_the_plain_numpy_reference(seed):
    # every particle a candidate, on a disordered layer with a drop and a small hole
    rng = np.random.default_rng(seed)
    x, nf, row = _layer(nx=16, ny=8, jitter=0.45, seed=seed)
    fluid = x[:nf]
    keep = np.hypot(fluid[:, 0] - 8.0, fluid[:, 1] - 4.0) > 1.2
    fluid = np.vstack([fluid[keep], [[8.0, 11.0]] + rng.uniform(-0.3, 0.3, (1, 2))])
    x = np.vstack([fluid, x[nf:]])
    nf = len(fluid)
    full = rng.random(nf) < 0.8
    surface = np.ones(nf, dtype=bool)
    physics.connected_air_surface(x, 1.0, H, nf, full, surface)
    expected = naive.connected_air_surface(x, 1.0, H, nf, full, np.ones(nf, dtype=bool))
    np.testing.assert_array_equal(surface, expected)
    assert 0 < surface[full].sum() < full.sum()
