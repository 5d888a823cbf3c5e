"""The lid-driven cavity at Re 100 (issue 4): centreline profiles against the converged
finite-difference solution (reference_data/cavity_fd_reference.csv, Re 100) and Ghia et al.
(1982) (ghia1982_cavity.csv, whose own error is up to 0.9 % of the lid speed at Re 100).

Errors are the max centreline deviation in lid speeds. The preset blends the direct Laplacian
into the viscous term above Re 1 (viscous_blend = 0.5); the paper's nested term alone fails.
"""

import numpy as np
import pytest

from fpm_core import RunError
from fpm_core.references import ghia_reference
from fpm_core.validation import cavity_case, cavity_errors

TARGET = 0.03  # the target, at 64x64 or finer


def test_nested_viscous_term_alone_lets_the_lid_row_zig_zag_grow(tmp_path):
    # measured: the run stops at t = 0.0115 s (32²) when a top-row particle reaches |ρ/ρ0 − 1| = 0.5
    with pytest.raises(RunError, match=r"rho/rho0") as stop:
        cavity_case("fpm", 32, tmp_path, re=100.0, t_end=0.05, viscous_blend=0.0)
    assert stop.value.t < 0.03


def test_re100_at_32_runs_and_is_within_target(tmp_path):
    # measured at t = 0.1 s: 1.15 % (u), 1.35 % (v); density deviation 3.8 % (M = 0.1)
    spec, result, _, errors = cavity_case("fpm", 32, tmp_path, re=100.0, t_end=0.1)
    assert spec.discretisation.viscous_blend == 0.5
    assert max(errors.values()) < TARGET, errors
    assert np.isfinite(result.frame(-1)["velocity"]).all()
    assert result.diagnostics["max_density_deviation"].max() < 0.08


@pytest.mark.slow
def test_re100_at_64_against_the_converged_reference_and_ghia(tmp_path):
    # measured at t = 0.3 s: 0.42 % (u), 0.33 % (v) against the FD reference; 0.31 % at 0.1 s
    spec, result, _, errors = cavity_case("fpm", 64, tmp_path, re=100.0, t_end=0.3)
    assert max(errors.values()) < TARGET / 3, errors
    ghia = cavity_errors(result, spec, reference=ghia_reference)
    assert max(ghia.values()) < 0.015, ghia  # Ghia's own error is up to 0.009
    assert result.diagnostics["max_density_deviation"].max() < 0.08


L_OVER_U = 0.01  # s: lid 0.1 m/s over the 1 mm cavity at Re 100


def test_lagrangian_cavity_runs_with_the_transport_velocity_and_stops_without(tmp_path):
    """Issue 12, the Lagrangian cavity at Re 100, 32² (docs/validation.md, "Lagrangian cavity"): with the
    preset's moving-particle defaults above Re 1 (Adami et al. 2013: transport velocity, p_b = ρ0 c², and the
    summation density, on three rows of lattice walls with the extrapolated no-slip velocity, h = 1.3 dx, and
    the bulk viscosity ζ/ρ = c h) measured at 2 L/U: max |ρ/ρ0 − 1| = 0.020, mean ρ/ρ0 − 1 = +0.29 % (the
    continuity density of an earlier preset: −3 %, falling 1.5 % per L/U), packing 1.003 (before the bulk
    viscosity 0.026, +0.44 %, 1.004). The same scene without the transport velocity (and without the bulk
    viscosity: with it, and no transport velocity, the run reached 2 L/U, not examined further) stops
    at 1.04 L/U (a fluid particle crosses a wall)."""
    from fpm_core import run

    spec, result, _, _ = cavity_case("fpm", 32, tmp_path / "transported", re=100.0, t_end=2.0 * L_OVER_U,
                                     frame="lagrangian")
    assert spec.discretisation.transport_velocity is not None and spec.discretisation.density == "summation"
    assert result.times[-1] >= 2.0 * L_OVER_U - 1e-12
    assert result.diagnostics["max_density_deviation"].max() < 0.05
    assert result.diagnostics["packing"].max() < 1.02
    frame = result.frame(-1)
    assert abs(frame["density"][frame["kind"] == 0].mean() / spec.fluid.rho0 - 1.0) < 0.01
    plain = spec.model_copy(update={"discretisation": spec.discretisation.model_copy(
        update={"transport_velocity": None}), "stabilisers": spec.stabilisers.model_copy(
        update={"bulk_viscosity": 0.0})})
    with pytest.raises(RunError) as stop:
        run(plain, tmp_path / "plain")
    assert stop.value.t < 1.5 * L_OVER_U
