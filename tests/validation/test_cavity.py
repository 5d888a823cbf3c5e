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


@pytest.mark.slow
def test_lagrangian_cavity_re100_at_64_keeps_its_mass_and_its_mean_field_is_within_3_percent(tmp_path):
    """Issue 12's Lagrangian cavity, Re 100, 64², preset defaults (Adami et al. 2013: transport velocity and
    summation density, lattice walls with the extrapolated no-slip velocity, h = 1.3 dx; docs/validation.md,
    "Lagrangian cavity"), against cavity_fd_reference.csv (Re 100), frames every 0.04 L/U to 10 L/U (23 273
    steps). The mass is steady: mean ρ/ρ0 − 1 from −0.01 to +0.31 % in every frame (the previous preset's
    continuity density: −13.7 % at 10 L/U). The issue's 3 % is met by the centreline profiles averaged over
    the frames after 9 L/U (26): measured u 1.03 %, v 0.53 %. The instantaneous field is NOT steady: each
    frame of the last L/U is u 1.2–5.2 %, v 1.5–5.6 % off (the last one, at 10.00 L/U, 1.75 / 1.83 %), so the
    bound on each of those frames (6 %) and on max |ρ/ρ0 − 1| (0.113 at 0.88 L/U) only guard what is reached."""
    from fpm_core import run
    from fpm_core.validation import cavity_errors, cavity_spec

    lid_time = 0.01  # s
    spec = cavity_spec("fpm", 64, re=100.0, t_end=10.0 * lid_time, frame="lagrangian")
    spec = spec.model_copy(update={"output": spec.output.model_copy(
        update={"every": round(0.04 * lid_time / spec.time.dt)})})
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
        assert max(errors.values()) < 0.06, (result.times[k], errors)
    assert result.diagnostics["max_density_deviation"].max() < 0.15
