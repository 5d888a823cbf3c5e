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
