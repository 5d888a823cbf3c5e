"""Monaghan's (1994) elliptical drop (preset ``elliptical_drop``): semi-axes against the analytic ODE
(fpm_core.references.elliptical_drop_axes, RK4, tested in tests/unit/test_references.py).

Target (issue 12): semi-major axis within 0.5 % of the ODE at t = 0.0076 s with dx = 0.025 m.
"""

import pytest

from fpm_core.validation import elliptical_drop_case


def test_coarse_drop_follows_the_ode(tmp_path):
    # fast check at dx = 0.05 m (655 steps): measured semi-major +0.36 %, semi-minor −1.6 %
    _, result, err = elliptical_drop_case(tmp_path, resolution=20)
    assert err["t"] == pytest.approx(0.0076, rel=1e-3)
    assert abs(err["semi_major"]) <= 0.005, err
    assert abs(err["semi_minor"]) <= 0.025, err
    assert result.diagnostics["max_density_deviation"].max() < 0.01


@pytest.mark.slow
def test_drop_at_dx_0025_meets_the_target(tmp_path):
    # measured: semi-major +0.081 % (b = 1.9461 m against 1.9445), semi-minor −1.25 %
    _, _, err = elliptical_drop_case(tmp_path, resolution=40)
    assert abs(err["semi_major"]) <= 0.005, err
    assert abs(err["semi_minor"]) <= 0.02, err
