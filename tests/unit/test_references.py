"""Reference solutions: the series solve their PDEs, and the loaders return the published values."""

from __future__ import annotations

import numpy as np
import pytest

from fpm_core.references import (
    cavity_reference,
    couette_series,
    dam_break_reference,
    dam_break_table1,
    ghia_reference,
    poiseuille_series,
)

# Morris, Fox & Zhu (1997) / Liu, Xie & Liu (2005) channel: L = 1 mm, ν = 1e-6 m²/s.
L, NU, F, V0 = 1e-3, 1e-6, 2e-4, 2.5e-5
POISEUILLE = {"force": F, "nu": NU, "width": L}
COUETTE = {"wall_speed": V0, "nu": NU, "width": L}
Y = np.linspace(0.0, L, 41)


def test_poiseuille_starts_at_rest_and_reaches_the_parabola():
    np.testing.assert_array_equal(poiseuille_series(Y, 0.0, **POISEUILLE), 0.0)
    # Just after the start the fluid has only felt the force: u ≈ F t away from the walls.
    t = 1e-6
    interior = (Y > 0.1 * L) & (Y < 0.9 * L)
    np.testing.assert_allclose(poiseuille_series(Y[interior], t, **POISEUILLE), F * t, rtol=1e-6)
    steady = F / (2 * NU) * Y * (L - Y)
    np.testing.assert_allclose(poiseuille_series(Y, 50.0, **POISEUILLE), steady, rtol=0, atol=1e-12 * steady.max())
    assert poiseuille_series(L / 2, 50.0, **POISEUILLE) == pytest.approx(F * L**2 / (8 * NU), rel=1e-12)


def test_poiseuille_is_still_below_steady_at_half_a_second():
    # README: slowest mode decays with L²/(π²ν) ≈ 0.1 s, so at t = 0.5 s the peak is ~0.7 % low.
    peak = poiseuille_series(L / 2, 0.5, **POISEUILLE)
    deficit = 1 - peak / (F * L**2 / (8 * NU))
    assert deficit == pytest.approx(32 / np.pi**3 * np.exp(-np.pi**2 * NU * 0.5 / L**2), rel=1e-3)
    assert 0.006 < deficit < 0.008


@pytest.mark.parametrize("y", [0.2 * L, 0.5 * L, 0.77 * L])
def test_poiseuille_satisfies_the_momentum_equation(y):
    t, dt, dy = 0.05, 1e-5, 1e-5 * L
    u = lambda yy, tt: poiseuille_series(yy, tt, **POISEUILLE)  # noqa: E731
    u_t = (u(y, t + dt) - u(y, t - dt)) / (2 * dt)
    u_yy = (u(y + dy, t) - 2 * u(y, t) + u(y - dy, t)) / dy**2
    assert u_t == pytest.approx(NU * u_yy + F, rel=1e-5)


def test_poiseuille_no_slip_on_both_plates():
    for t in (1e-4, 0.05, 1.0):
        np.testing.assert_allclose(poiseuille_series(np.array([0.0, L]), t, **POISEUILLE), 0.0, atol=1e-20)


def test_couette_starts_at_rest_and_becomes_linear():
    np.testing.assert_array_equal(couette_series(Y, 0.0, **COUETTE), np.where(Y == L, V0, 0.0))
    np.testing.assert_allclose(couette_series(Y, 50.0, **COUETTE), V0 * Y / L, rtol=0, atol=1e-12 * V0)
    # Early on the fluid far from the moving plate has not moved yet.
    assert abs(couette_series(0.5 * L, 1e-4, **COUETTE)) < 1e-12 * V0


@pytest.mark.parametrize("y", [0.2 * L, 0.5 * L, 0.9 * L])
def test_couette_satisfies_the_diffusion_equation(y):
    t, dt, dy = 0.05, 1e-5, 1e-5 * L
    u = lambda yy, tt: couette_series(yy, tt, **COUETTE)  # noqa: E731
    u_t = (u(y, t + dt) - u(y, t - dt)) / (2 * dt)
    u_yy = (u(y + dy, t) - 2 * u(y, t) + u(y - dy, t)) / dy**2
    assert u_t == pytest.approx(NU * u_yy, rel=1e-4, abs=1e-9 * V0)


def test_couette_wall_values():
    for t in (1e-4, 0.05, 1.0):
        np.testing.assert_allclose(couette_series(np.array([0.0, L]), t, **COUETTE), [0.0, V0], atol=1e-12 * V0)


def test_series_broadcast_and_reject_points_outside():
    u = poiseuille_series(Y[:, None], np.array([0.0, 0.1, 1.0])[None, :], **POISEUILLE)
    assert u.shape == (len(Y), 3)
    np.testing.assert_array_equal(u[:, 0], 0.0)
    with pytest.raises(ValueError):
        poiseuille_series(1.1 * L, 0.1, **POISEUILLE)
    with pytest.raises(ValueError):
        couette_series(0.5 * L, -1.0, **COUETTE)


def _extremum(coord: np.ndarray, value: np.ndarray, i: int) -> tuple[float, float]:
    """(location, value) of the parabola through nodes i-1, i, i+1: the README quotes sub-grid extrema."""
    a, b, c = np.polyfit(coord[i - 1 : i + 2], value[i - 1 : i + 2], 2)
    x = -b / (2 * a)
    return x, a * x**2 + b * x + c


@pytest.mark.parametrize(
    ("re", "u_min", "v_max", "v_min"),
    [
        (1, (0.536, -0.20775), (0.210, 0.18407), (0.791, -0.18483)),
        (100, (0.458, -0.21404), (None, 0.17957), (None, -0.25380)),
    ],
)
def test_cavity_reference_key_values(re, u_min, v_max, v_min):
    y, u = cavity_reference(re, "u_vertical_centreline")
    x, v = cavity_reference(re, "v_horizontal_centreline")
    assert len(y) == len(x) == 65 and np.all(np.diff(y) > 0) and np.all(np.diff(x) > 0)
    assert (u[0], u[-1], v[0], v[-1]) == (0.0, 1.0, 0.0, 0.0)  # no slip, lid u = 1
    for (where, expected), found in [
        (u_min, _extremum(y, u, np.argmin(u))),
        (v_max, _extremum(x, v, np.argmax(v))),
        (v_min, _extremum(x, v, np.argmin(v))),
    ]:
        assert found[1] == pytest.approx(expected, abs=3e-5)
        if where is not None:
            assert found[0] == pytest.approx(where, abs=2e-3)


def test_ghia_reference_matches_the_table_and_the_converged_solution():
    y, u = ghia_reference(100, "u_vertical_centreline")
    assert len(y) == 17 and np.all(np.diff(y) > 0)
    assert u[y == 0.4531] == pytest.approx(-0.21090)
    x, v = ghia_reference(1000, "v_horizontal_centreline")
    assert len(x) == 17 and v[x == 0.5] == pytest.approx(0.02526, abs=1e-5)
    # README: Ghia at Re 100 is within 0.005 (u) of the converged profile.
    y_fd, u_fd = cavity_reference(100, "u_vertical_centreline")
    assert np.max(np.abs(u - np.interp(y, y_fd, u_fd))) < 0.006


def test_cavity_loaders_reject_unknown_cases():
    with pytest.raises(ValueError, match="available"):
        cavity_reference(400, "u_vertical_centreline")
    with pytest.raises(ValueError, match="profile"):
        ghia_reference(100, "u_vs_y")


def test_dam_break_table1_as_printed_in_the_paper():
    table = dam_break_table1()
    np.testing.assert_array_equal(table.times, [0.71, 1.39, 2.10, 3.20])
    np.testing.assert_array_equal(table.HT_exp, [0.90, 0.76, 0.57, 0.32])
    np.testing.assert_array_equal(table.SR_exp, [1.33, 2.25, 3.22, 3.80])
    np.testing.assert_array_equal(table.SR_p, [1.41, 2.35, 3.45, 3.86])
    np.testing.assert_array_equal(table.HT_m, [0.90, 0.75, 0.56, 0.37])
    np.testing.assert_array_equal(table.SR_m, [1.56, 2.50, 3.75, 5.00])
    np.testing.assert_array_equal(table.HT_p, [0.90, 0.75, 0.56, 0.34])
    assert len(table) == 7 and table[0] is table.times  # also a tuple in the documented order


def test_dam_break_reference_series():
    series = dam_break_reference()
    assert len({dataset for dataset, _ in series}) == 10
    mm = series["MM1952_n2eq2_a2.25in", "front"]
    assert mm.t_norm_def == "T=t*sqrt(2g/a)" and mm.kind == "experimental"
    assert len(mm.t_norm) == 15 and np.all(np.diff(mm.t_norm) > 0) and np.all(np.isnan(mm.t_raw_s))
    ko = series["KO1996_via_dualsphysics", "front"]
    assert np.all(np.isfinite(ko.t_raw_s))
    # T = t √(2g/L) with g = 9.81, L = 1 m, as the file says it was computed.
    np.testing.assert_allclose(ko.t_norm, ko.t_raw_s * np.sqrt(2 * 9.81), rtol=1e-3)
    height = series["height_unattributed_jaxsph", "height"]
    assert height.value[0] == 1.0 and np.all(np.diff(height.value) < 0)


def test_drop_ode_keeps_its_invariants_and_converges():
    """Monaghan (1994) drop ODE: a b = R² (incompressible), A²(a² + b²) = 2A0² R² (kinetic energy, p = 0 on
    the surface); RK4 at 200 steps agrees with 20 000 to fourth order."""
    from fpm_core.references import elliptical_drop_axes

    fine = elliptical_drop_axes(0.0076)
    np.testing.assert_allclose(fine.a * fine.b, 1.0, rtol=1e-12)
    np.testing.assert_allclose(fine.rate**2 * (fine.a**2 + fine.b**2), 2e4, rtol=1e-12)
    coarse = elliptical_drop_axes(0.0076, steps=200)
    assert abs(coarse.b[-1] - fine.b[-1]) < 1e-9
    assert fine.b[-1] > 1.9 and fine.a[-1] < 0.53  # the drop stretches along y to b ≈ 1.94 (v = 100 y)


def test_drop_ode_starts_as_its_taylor_series():
    """At t → 0 (a = b, so Ȧ = 0): a = R(1 + A t + A² t²/2 + O(t³)), b = R(1 − A t + A² t²/2 + O(t³))."""
    from fpm_core.references import elliptical_drop_axes

    t, rate = 1e-4, -100.0
    d = elliptical_drop_axes(t, steps=100)
    assert d.a[-1] == pytest.approx(1 + rate * t + (rate * t) ** 2 / 2, abs=5 * abs(rate * t) ** 3)
    assert d.b[-1] == pytest.approx(1 - rate * t + (rate * t) ** 2 / 2, abs=5 * abs(rate * t) ** 3)


def test_drop_pressure_expression_is_the_analytic_field():
    from fpm_core.expressions import evaluate
    from fpm_core.references import elliptical_drop_pressure

    x = np.array([[0.0, 0.0], [0.6, 0.8], [0.5, 0.0]])
    np.testing.assert_allclose(evaluate(elliptical_drop_pressure(1.0), x), [5000.0, 0.0, 3750.0])


def test_taylor_green_field_is_divergence_free_and_decays():
    from fpm_core.references import taylor_green_decay, taylor_green_velocity

    x = np.random.default_rng(1).uniform(0, 1, (50, 2))
    eps = 1e-6
    div = ((taylor_green_velocity(x + [eps, 0], 0.3, 100)[:, 0] - taylor_green_velocity(x - [eps, 0], 0.3, 100)[:, 0])
           + (taylor_green_velocity(x + [0, eps], 0.3, 100)[:, 1]
              - taylor_green_velocity(x - [0, eps], 0.3, 100)[:, 1])) / (2 * eps)
    np.testing.assert_allclose(div, 0.0, atol=1e-7)
    peak = np.linalg.norm(taylor_green_velocity(np.array([[0.0, 0.25]]), 2.0, 100.0), axis=1)[0]
    assert peak == pytest.approx(np.exp(-8 * np.pi**2 * 2.0 / 100.0), rel=1e-12) == pytest.approx(
        taylor_green_decay(2.0, 100.0))
