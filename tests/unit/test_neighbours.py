"""Cell-linked-list neighbour search agrees exactly with brute force (fpm_core.naive)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fpm_core import find_neighbours, naive
from fpm_core.neighbours import Box, _build


def _assert_same(x, radius, periodic):
    fast = find_neighbours(x, radius, periodic)
    slow = naive.neighbour_sets(x, radius, periodic)
    for i, expected in enumerate(slow):
        found = fast.of(i).tolist()
        assert len(found) == len(set(found)), f"duplicate neighbours of {i}"
        assert set(found) == expected, f"particle {i}"


@settings(max_examples=60, deadline=None)
@given(
    dim=st.integers(1, 3),
    n=st.integers(1, 120),
    seed=st.integers(0, 2**31 - 1),
    radius=st.floats(0.01, 0.49),
    periodic_axes=st.lists(st.booleans(), min_size=3, max_size=3),
    variable=st.booleans(),
)
def test_matches_brute_force(dim, n, seed, radius, periodic_axes, variable):
    rng = np.random.default_rng(seed)
    x = rng.random((n, dim))
    periodic = [(0.0, 1.0) if p else None for p in periodic_axes[:dim]]
    r = radius * rng.uniform(0.5, 1.0, n) if variable else radius
    _assert_same(x, r, periodic)


def test_periodic_box_with_one_or_two_cells(rng):
    # the box is only 2-3 search radii long: neighbour cells must not be visited twice
    x = rng.random((200, 2)) * [0.9, 3.0]
    _assert_same(x, 0.44, [(0.0, 0.9), None])
    _assert_same(x, 0.3, [(0.0, 0.9), (0.0, 3.0)])


@pytest.mark.parametrize("length", [0.3, 0.5])
def test_solver_list_on_a_periodic_axis_shorter_than_the_search_diameter(rng, length):
    # the channel presets at 4-10 particles across: the Verlet radius exceeds half the periodic
    # length, so each pair is listed once, by its minimum image (find_neighbours refuses this)
    x = rng.random((150, 2)) * [length, 2.0]
    periodic = [(0.0, length), None]
    box = Box.from_periodic(periodic, 2)
    radius = np.full(150, 0.26)
    start, index = _build(x, radius, box.lo, box.length, 150)
    for i, expected in enumerate(naive.neighbour_sets(x, radius, periodic)):
        row = index[start[i]:start[i + 1]].tolist()
        assert len(row) == len(set(row)) and set(row) == expected, i


def test_positions_outside_periodic_interval_are_wrapped(rng):
    x = rng.random((100, 2))
    shifted = x + [3.0, 0.0]
    periodic = [(0.0, 1.0), None]
    a, b = find_neighbours(x, 0.2, periodic), find_neighbours(shifted, 0.2, periodic)
    assert all(set(a.of(i)) == set(b.of(i)) for i in range(100))


def test_far_stray_particle_does_not_exhaust_memory(rng):
    x = np.vstack([rng.random((50, 2)), [[1e9, -1e9]]])
    _assert_same(x, 0.1, None)


def test_bad_input():
    with pytest.raises(ValueError, match="shape"):
        find_neighbours(np.zeros((3, 4)), 0.1)
    with pytest.raises(ValueError, match="NaN"):
        find_neighbours(np.array([[0.0, np.nan]]), 0.1)
    with pytest.raises(ValueError, match="half the periodic length"):
        find_neighbours(np.zeros((3, 1)), 0.6, [(0.0, 1.0)])


@pytest.mark.parametrize("periodic", [None, [(0.0, 1.0), None]])
def test_rows_past_lead_list_only_leading_neighbours_in_the_same_order(rng, periodic):
    x = rng.random((300, 2))
    radius = np.full(300, 0.12)
    box = Box.from_periodic(periodic, 2)
    full_start, full_index = _build(x, radius, box.lo, box.length, 300)
    start, index = _build(x, radius, box.lo, box.length, 200)
    for i in range(300):
        row = full_index[full_start[i]:full_start[i + 1]]
        expected = row if i < 200 else row[row < 200]
        np.testing.assert_array_equal(index[start[i]:start[i + 1]], expected)
