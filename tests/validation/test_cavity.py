"""Fig. 7 of the paper: the shear-driven cavity at Re = 1, 40×40, centreline profiles against the
grid-converged finite-difference solution (reference_data/cavity_fd_reference.csv, Re 1).

Errors are the max deviation over the 63 interior reference points, in lid speeds.
"""

import numpy as np
import pytest

from fpm_core.validation import cavity_case

TARGET = 0.01  # the target: met with the direct Laplacian (0.24 %), NOT with the paper's nested term (1.25 %)
MEASURED_BOUND = 0.0135


def test_fpm_cavity_reaches_steady_state_near_reference(tmp_path):
    spec, result, row, errors = cavity_case("fpm", 40, tmp_path)
    assert result.times[-1] == pytest.approx(0.5)
    assert errors["u_vertical_centreline"] <= MEASURED_BOUND, errors
    assert errors["v_horizontal_centreline"] <= 0.005, errors
    assert row.max_error == max(errors.values()) and 0 < row.rms_error < row.max_error  # RMS over both profiles
    # steady: the last two frames (0.45 s, 0.5 s) agree far better than the error itself
    from fpm_core.validation import cavity_errors
    before = cavity_errors(result, spec, -2)
    assert abs(before["u_vertical_centreline"] - errors["u_vertical_centreline"]) < 1e-3
    assert result.diagnostics["max_density_deviation"][-1] < 0.02


def test_fpm_cavity_error_is_first_order_in_dx(tmp_path):
    # the centreline error nearly halves from 20x20 (measured 2.34 %) to 40x40 (1.25 %): a first-order
    # boundary error, from the lid corners' velocity jump; the channels converge at second order
    _, _, coarse, _ = cavity_case("fpm", 20, tmp_path / "20")
    _, _, fine, _ = cavity_case("fpm", 40, tmp_path / "40")
    ratio = coarse.max_error / fine.max_error
    assert 1.6 < ratio < 2.6, (coarse.max_error, fine.max_error)


def test_fpm_cavity_with_the_direct_laplacian_meets_the_target(tmp_path):
    # discretisation.viscous_blend = 1: measured 0.235 % (u) and 0.085 % (v) of the lid speed at 40x40
    _, _, _, errors = cavity_case("fpm", 40, tmp_path, viscous_blend=1.0)
    assert errors["u_vertical_centreline"] <= TARGET / 3, errors
    assert errors["v_horizontal_centreline"] <= TARGET / 3, errors


@pytest.mark.slow
def test_lagrangian_cavity_re100_at_64_keeps_its_mass_and_is_within_3_percent_but_not_steady(tmp_path):
    """Issue 12's Lagrangian cavity, Re 100, 64², preset defaults (Adami et al. 2013: transport velocity and
    summation density, lattice walls with the extrapolated no-slip velocity, h = 1.3 dx, and the bulk
    viscosity ζ/ρ = c h; docs/validation.md, "Lagrangian cavity"), against cavity_fd_reference.csv (Re 100),
    frames every 0.04 L/U to 10 L/U (23 273 steps). Measured: mean ρ/ρ0 − 1 from −0.005 to +0.29 % in every
    frame; the profiles averaged over the 26 frames after 9 L/U u 0.72 %, v 0.44 % (issue 12's 3 %); each of
    those frames 1.07–3.24 %; max |ρ/ρ0 − 1| 0.051. Steadiness over the last 2 L/U
    (validation.cavity_steadiness): the profiles change by up to 4.84 % of U within one L/U and the frames' max
    deviation swings by 3.00 % (without the bulk viscosity 6.31 / 4.23 %, PySPH's TVF example at 64²
    7.34 / 3.51 %): NOT steady by validation.STEADY_CHANGE (0.5 %); the bounds 5.5 % and 3.5 % only guard
    what the bulk viscosity gained."""
    from fpm_core import run
    from fpm_core.validation import STEADY_CHANGE, cavity_errors, cavity_steadiness, lagrangian_cavity_spec

    lid_time = 0.01  # s
    spec = lagrangian_cavity_spec(64, 10.0, 0.04)
    assert spec.stabilisers.bulk_viscosity > 0.0
    result = run(spec, tmp_path)
    assert result.times[-1] >= 10.0 * lid_time - 1e-12
    means = [result.frame(k)["density"][result.frame(k)["kind"] == 0].mean() / spec.fluid.rho0 - 1.0
             for k in range(len(result.times))]
    assert max(abs(m) for m in means) < 0.005, means
    last = [k for k in range(len(result.times)) if result.times[k] > 9.0 * lid_time + 1e-12]
    assert len(last) == 26
    averaged = cavity_errors(result, spec, averaged_over=last)
    assert max(averaged.values()) <= 0.03, averaged
    for k in last:
        errors = cavity_errors(result, spec, k)
        assert max(errors.values()) < 0.04, (result.times[k], errors)
    assert result.diagnostics["max_density_deviation"].max() < 0.08
    steady = cavity_steadiness(result, spec)
    assert steady["change"] < 0.055 and steady["swing"] < 0.035, steady
    assert steady["change"] > STEADY_CHANGE  # not steady: update docs/validation.md when this fails


def test_lagrangian_cavity_bulk_viscosity_damps_its_sound_at_32(tmp_path):
    """The preset's bulk viscosity (ζ/ρ = c h) damps the Lagrangian cavity's standing sound waves, the larger
    part of its unsteadiness (docs/validation.md, "Lagrangian cavity"): at 32², Re 100, the fluid's mean
    velocity fluctuates over 1–3 L/U by 0.89 % of U (rms, the larger component; 1.81 % without it, the
    lowest acoustic mode at ~4.75 per L/U); bound 1.2 %. The last frame's profiles are within 12 % of
    cavity_fd_reference.csv (measured u 8.57, v 8.98 % at 3 L/U: the field is still developing)."""
    from fpm_core import run
    from fpm_core.validation import cavity_errors, lagrangian_cavity_spec

    lid_time = 0.01  # s
    spec = lagrangian_cavity_spec(32, 3.0, 0.04)
    result = run(spec, tmp_path)
    frames = [k for k in range(len(result.times)) if result.times[k] >= lid_time - 1e-12]
    lid = spec.geometry.walls[-1].velocity[0]
    mean_velocity = np.array([result.frame(k)["velocity"][result.frame(k)["kind"] == 0].mean(axis=0) / lid
                              for k in frames])
    assert mean_velocity.std(axis=0).max() < 0.012, mean_velocity.std(axis=0)
    assert max(cavity_errors(result, spec).values()) < 0.12
