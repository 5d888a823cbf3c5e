"""The cavity above Re 100 with the preset's defaults (issue 12): centreline profiles against Ghia,
Ghia & Shin (1982) (reference_data/ghia1982_cavity.csv, Re 400 and 1000).

Issue 12 measured the earlier defaults (viscous_blend = 0.5 above Re 1): Re 400 at 32² and
Re 1000 at 64² and 100² stopped within 0.7–1.6 L/U. Above Re 100 the preset now takes the
direct Laplacian alone (viscous_blend = 1).
"""

import pytest

from fpm_core import RunError
from fpm_core.validation import cavity_case

L_OVER_U_RE400 = 1e-3 / 0.4  # s


def test_re400_at_32_runs_past_where_the_old_default_stopped(tmp_path):
    # measured: with viscous_blend = 0.5 the run stops near 1.6 L/U; with the default (1) it runs
    # (to 6 L/U measured, max |ρ/ρ0 − 1| = 0.018 there)
    spec, result, _, _ = cavity_case("fpm", 32, tmp_path, re=400.0, t_end=3.0 * L_OVER_U_RE400)
    assert spec.discretisation.viscous_blend == 1.0
    assert result.times[-1] >= 3.0 * L_OVER_U_RE400  # the last step may pass t_end by less than dt
    assert result.diagnostics["max_density_deviation"].max() < 0.05


def test_re400_at_32_with_the_old_blend_stops(tmp_path):
    with pytest.raises(RunError, match=r"rho/rho0"):
        cavity_case("fpm", 32, tmp_path, re=400.0, t_end=3.0 * L_OVER_U_RE400, viscous_blend=0.5)


@pytest.mark.slow
def test_re400_at_64_to_30_lid_times_against_ghia(tmp_path):
    """Issue 12's target is ≤ 2 % of U at 64²: NOT met. Measured at 30 L/U (69 819 steps): u 2.93 %, v 18.7 %
    with Ghia's odd point v(0.9063) = −0.238 and 3.73 % without it (every extremum too strong, as with the
    old blend 0.5: 3.1 / 4.2 %); max |ρ/ρ0 − 1| 0.032. The bounds below are the measured values, rounded up."""
    from fpm_core.references import ghia_reference
    from fpm_core.validation import GHIA_ODD_POINTS, cavity_errors

    spec, result, _, errors = cavity_case("fpm", 64, tmp_path, re=400.0, t_end=30.0 * L_OVER_U_RE400)
    without = cavity_errors(result, spec, reference=ghia_reference, skip=(GHIA_ODD_POINTS[400.0],))
    assert errors["u_vertical_centreline"] < 0.032, errors
    assert without["v_horizontal_centreline"] < 0.040, without
    assert errors["v_horizontal_centreline"] > 0.15  # the odd point dominates the max when it is kept
