"""The cavity above Re 100 with the preset's defaults (issue 12): centreline profiles against Ghia,
Ghia & Shin (1982) (reference_data/ghia1982_cavity.csv, Re 400 and 1000).

Issue 12 measured the earlier defaults (viscous_blend = 0.5 above Re 1): Re 400 at 32² and
Re 1000 at 64² and 100² stopped within 0.7–1.6 L/U. Above Re 100 the preset now takes the
direct Laplacian alone (viscous_blend = 1), the upwind dissipation (upwinding = 2), the walls'
extrapolated ρ in ∇ρ (wall_density), the Wendland C2 kernel and h = 0.9 dx (second pass;
docs/validation.md).
"""

import pytest

from fpm_core import RunError, run
from fpm_core.scene import FLUID
from fpm_core.validation import cavity_case, cavity_spec

L_OVER_U_RE400 = 1e-3 / 0.4  # s


def test_re400_at_32_runs_past_where_the_old_default_stopped(tmp_path):
    # measured: with viscous_blend = 0.5 the run stops near 1.6 L/U; with the default (1) it runs
    # (to 6 L/U measured, max |ρ/ρ0 − 1| = 0.018 there)
    spec, result, _, _ = cavity_case("fpm", 32, tmp_path, re=400.0, t_end=3.0 * L_OVER_U_RE400)
    assert spec.discretisation.viscous_blend == 1.0
    assert result.times[-1] >= 3.0 * L_OVER_U_RE400  # the last step may pass t_end by less than dt
    assert result.diagnostics["max_density_deviation"].max() < 0.05


L_OVER_U_RE1000 = 1e-3 / 1.0  # s


def test_re1000_at_32_runs_with_the_upwind_dissipation_and_stops_without(tmp_path):
    # measured: the defaults (upwinding 2, Wendland C2, h = 0.9 dx) run to 6 L/U (max |ρ/ρ0 − 1| 0.008); with
    # upwinding 0 the run stops at 3.7 L/U next to the downstream lid corner (cubic spline, h = 1.0 dx: at 3.0 L/U;
    # h = 1.1 dx and the walls' ρ0: at 1.3 L/U)
    spec, result, _, _ = cavity_case("fpm", 32, tmp_path / "upwind", re=1000.0, t_end=4.0 * L_OVER_U_RE1000)
    assert spec.discretisation.upwinding == 2.0 and spec.discretisation.kernel == "wendland_c2"
    assert result.times[-1] >= 4.0 * L_OVER_U_RE1000
    assert result.diagnostics["max_density_deviation"].max() < 0.03
    with pytest.raises(RunError, match=r"rho/rho0") as stop:
        cavity_case("fpm", 32, tmp_path / "central", re=1000.0, t_end=4.0 * L_OVER_U_RE1000, upwinding=0.0)
    assert stop.value.t < 3.9 * L_OVER_U_RE1000


def test_extrapolated_wall_density_keeps_the_mass(tmp_path):
    """With the walls at ρ0 in ∇ρ the mean density fell 2.4 % over 30 L/U at 64² (issue 12). Measured here (32²,
    Re 400, 3 L/U, defaults otherwise): mean ρ/ρ0 − 1 = −0.003 % with the walls' extrapolated ρ, −0.081 % with
    ρ0 (with the cubic spline at h = 1.0 dx: −0.14 / −0.24 %; see docs/validation.md for 64²)."""
    drift = {}
    for wall_density in ("extrapolated", "rest"):
        spec = cavity_spec("fpm", 32, 400.0, 3.0 * L_OVER_U_RE400)
        spec = spec.model_copy(update={"discretisation": spec.discretisation.model_copy(
            update={"wall_density": wall_density})})
        result = run(spec, tmp_path / wall_density)
        frame = result.frame(-1)
        drift[wall_density] = float(frame["density"][frame["kind"] == FLUID].mean() / spec.fluid.rho0 - 1.0)
    assert abs(drift["extrapolated"]) < 0.2 * abs(drift["rest"]), drift


@pytest.mark.slow
def test_re400_at_64_to_30_lid_times_against_ghia(tmp_path):
    """Issue 12's target is ≤ 2 % of U at 64², met without Ghia's odd point v(0.9063) = −0.238. Measured at
    30 L/U (69 819 steps): u 1.46 %, v 15.8 % with the odd point and 1.59 % without it (before upwinding, the
    walls' extrapolated ρ, Wendland C2 and h = 0.9 dx: 2.93 / 3.73 %); mean ρ/ρ0 − 1 = +0.29 % (before:
    −2.4 %). The bounds are the measured values, rounded up (and the target)."""
    from fpm_core.references import ghia_reference
    from fpm_core.validation import GHIA_ODD_POINTS, cavity_errors

    spec, result, _, errors = cavity_case("fpm", 64, tmp_path, re=400.0, t_end=30.0 * L_OVER_U_RE400)
    without = cavity_errors(result, spec, reference=ghia_reference, skip=(GHIA_ODD_POINTS[400.0],))
    assert errors["u_vertical_centreline"] < 0.016, errors
    assert without["v_horizontal_centreline"] < 0.017, without
    assert errors["v_horizontal_centreline"] > 0.15  # the odd point dominates the max when it is kept
    frame = result.frame(-1)
    assert abs(frame["density"][frame["kind"] == FLUID].mean() / spec.fluid.rho0 - 1.0) < 0.004


@pytest.mark.slow
def test_re1000_at_100_runs_30_lid_times_against_ghia(tmp_path):
    """Issue 12: Re 1000 at 100² with the defaults runs to steady state, ≤ 3 % of U off Ghia. Measured at
    30 L/U (109 091 steps, 385 s wall): u 1.77 %, v 2.10 % (1.33 / 1.65 at 25 L/U; the old default blend 0.5
    stopped near 1 L/U; with the cubic spline at h = 1.0 dx 3.08 / 2.96 %). Bounds: the measured values,
    rounded up."""
    spec, result, _, errors = cavity_case("fpm", 100, tmp_path, re=1000.0, t_end=30.0 * L_OVER_U_RE1000)
    assert result.times[-1] >= 30.0 * L_OVER_U_RE1000
    assert errors["u_vertical_centreline"] < 0.018, errors
    assert errors["v_horizontal_centreline"] < 0.022, errors
