"""Taylor–Green vortex, Re 100, Lagrangian (preset ``taylor_green``), against the exact solution
(fpm_core.references.taylor_green_velocity: u = −e^{−8π²t/Re} cos 2πx sin 2πy, …).

Targets (issue 12): at 50×50, t = 2, max-velocity decay error and L1 velocity error ≤ 1 %;
at 100×100 ≤ 0.3 % with an observed order ≥ 1.5. Errors: max|v| / max|v_exact| − 1 over the
particles, and mean |v − v_exact| / max|v_exact|.
"""

import math

import pytest

from fpm_core.validation import taylor_green_case


def test_coarse_vortex_decays_at_the_exact_rate(tmp_path):
    # fast check, 20×20 to t = 0.4 (291 steps): measured decay error +0.15 %, L1 1.6 %
    _, _, row = taylor_green_case(tmp_path, resolution=20, t_end=0.4)
    assert abs(row.decay_error) < 0.005, row
    assert row.l1_error < 0.025, row


@pytest.mark.slow
def test_taylor_green_50_meets_the_1_percent_targets(tmp_path):
    # measured: decay error +0.064 %, L1 0.139 % at t = 2 (3637 steps)
    _, _, row = taylor_green_case(tmp_path, resolution=50, t_end=2.0)
    assert abs(row.decay_error) <= 0.01, row
    assert row.l1_error <= 0.01, row


@pytest.mark.slow
def test_taylor_green_100_and_observed_order(tmp_path):
    # measured: 100×100 decay +0.043 %, L1 0.042 % (7273 steps, 21 min on a shared core); L1 order 1.72
    _, _, coarse = taylor_green_case(tmp_path / "50", resolution=50, t_end=2.0)
    _, _, fine = taylor_green_case(tmp_path / "100", resolution=100, t_end=2.0)
    assert abs(fine.decay_error) <= 0.003, fine
    assert fine.l1_error <= 0.003, fine
    assert math.log2(coarse.l1_error / fine.l1_error) >= 1.5, (coarse, fine)
