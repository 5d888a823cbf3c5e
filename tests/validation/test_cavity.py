"""Fig. 7 of the paper: the shear-driven cavity at Re = 1, 40×40, centreline profiles against the
grid-converged finite-difference solution (reference_data/cavity_fd_reference.csv, Re 1).

Errors are the max deviation over the 63 interior reference points, in lid speeds.
"""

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
