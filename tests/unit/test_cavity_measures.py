"""The cavity's steadiness measure (validation.profile_steadiness) on synthetic profiles with known answers."""

import numpy as np
import pytest

from fpm_core.references import CAVITY_PROFILES, cavity_reference
from fpm_core.validation import STEADY_CHANGE, profile_steadiness


def _profiles(offset: float) -> dict:
    """The FD reference's Re 100 profiles at their inner points, shifted by ``offset`` (fraction of U)."""
    out = {}
    for profile in CAVITY_PROFILES:
        coord, value = cavity_reference(100.0, profile)
        inner = (coord > 0.0) & (coord < 1.0)
        out[profile] = (coord[inner], value[inner] + offset)
    return out


def test_a_steady_profile_on_the_reference_has_no_change_swing_or_deviation():
    times = np.arange(0, 101) * 0.04
    s = profile_steadiness(times, [_profiles(0.0)] * len(times), 1.0, 100.0)
    assert s["frames"] == 51  # 2 L/U of frames every 0.04 L/U, both ends included
    assert max(s[k] for k in ("change", "swing", "worst", "u", "v", "u_averaged", "v_averaged")) < 1e-12
    assert s["change"] <= STEADY_CHANGE


@pytest.mark.parametrize("lid_time", [1.0, 0.01])
def test_a_drifting_profile_changes_by_its_drift_per_lid_time(lid_time):
    """Offset a·t/(L/U): change a per L/U, swing 2a over the 2-L/U window, worst and last a·t_end, and the
    window's mean offset a·(t_end − 1)."""
    rate = 0.003
    times = np.arange(0, 201) * 0.04 * lid_time  # to 8 L/U
    s = profile_steadiness(times, [_profiles(rate * t / lid_time) for t in times], lid_time, 100.0)
    assert s["change"] == pytest.approx(rate, rel=1e-9)
    assert s["swing"] == pytest.approx(2.0 * rate, rel=1e-9)
    assert s["worst"] == pytest.approx(8.0 * rate, rel=1e-9) and s["u"] == pytest.approx(8.0 * rate, rel=1e-9)
    assert s["u_averaged"] == pytest.approx(7.0 * rate, rel=1e-9)
    assert s["v_averaged"] == pytest.approx(7.0 * rate, rel=1e-9)
