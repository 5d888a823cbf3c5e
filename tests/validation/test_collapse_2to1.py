"""The 2:1 water column (width a, height 2a, tank 16 a; preset ``dam_break`` with ``width``,
``tank_length``) against Martin & Moyce (1952) and Koshizuka & Oka (1996) front histories,
Z = x_front / a against T = t √(2g/a) (``/work/shared/reference/dam_break_reference.csv``:
``MM1952_n2eq2_a2.25in``, ``MM1952_n2eq2_a1.125in``, ``KO1996_via_pysph``, ``KO1996_via_dualsphysics``;
the digitisations of one experiment differ by 5–10 % in time, see the reference README).

Issue 11 targets, 50×100 to T = 10: RMS ≤ 0.3 a against MM a = 2.25 in over T ≤ 9.2, ≤ 0.2 a
against MM a = 1.125 in and KO. Not met (measured, ``python -m pytest -m slow -s
tests/validation/test_collapse_2to1.py``, preset physics, no AV with the walls; FPM with the reversed
pressure self-coupling, which moved it from 0.441 / 0.474 / 0.322 / 0.223):

| method | MM 2.25 in (T ≤ 9.2) | MM 1.125 in | KO pysph | KO DualSPHysics |
|---|---|---|---|---|
| FPM | 0.336 | 0.511 | 0.348 | 0.248 |
| SPH | 0.736 | 0.645 | 0.353 | 0.260 |

Both fronts lead: from T ≈ 1.5 (no gate in the model) and then run at dZ/dT ≈ 1.8 against the
experiment's 1.65 (the inviscid shallow-water limit is 2). With Monaghan's AV also between fluid and
wall particles (α = 0.2, the earlier preset) the front trails instead: FPM RMS 0.725 a against MM
2.25 in at T = 10 (0.77 with α 0.1 at the walls, to T = 8.85). Free-slip walls: 0.412 / 0.522 / 0.330 /
0.232 (docs/validation.md).
"""

import pytest

from fpm_core.validation import column_case, column_front_rms

MEASURED = {"fpm": {"MM1952_n2eq2_a2.25in": 0.336, "MM1952_n2eq2_a1.125in": 0.511, "KO1996_via_pysph": 0.348,
                    "KO1996_via_dualsphysics": 0.248},
            "sph": {"MM1952_n2eq2_a2.25in": 0.736, "MM1952_n2eq2_a1.125in": 0.645, "KO1996_via_pysph": 0.353,
                    "KO1996_via_dualsphysics": 0.260}}
TOLERANCE = 0.05  # of a: the wall-AV choice moves these by 0.1–0.5


@pytest.mark.slow
@pytest.mark.parametrize("method", ["fpm", "sph"])
def test_2to1_column_front_against_martin_moyce_and_koshizuka_oka(method, tmp_path):
    spec, result, error = column_case(method, tmp_path)
    assert error is None, error
    rms = column_front_rms(result, spec)
    print(f"\n{method} front RMS / a:", {k: round(v, 3) for k, v in rms.items()})
    for name, value in rms.items():
        assert value == pytest.approx(MEASURED[method][name], abs=TOLERANCE), (name, value)
    assert rms["MM1952_n2eq2_a2.25in"] > 0.3  # the target is missed (stated in the docstring)
    # the front stays in the tank: SPH's reaches the far wall (16 a) by T = 10, measured 16.004 with the dx/2
    # the measure adds (a particle through the wall would have stopped the run)
    assert result.diagnostics["surge_front"].max() < 16.0 + 0.05


@pytest.mark.slow
def test_2to1_column_without_clumping_is_one_front_that_leads_as_sph_s(tmp_path):
    """FPM with ``discretisation.continuity = "kernel"`` (docs/validation.md, "Why FPM particles clump in thin
    layers"; not the preset's): the packing stays below 1.15 (measured 1.096; the preset's reaches 1.57) and the
    spray ahead of the front is gone, so the front leads MM 2.25 in as SPH's does (measured 0.717 a, SPH 0.736,
    the preset 0.336) and further than the preset's."""
    spec, result, error = column_case("fpm", tmp_path, continuity="kernel")
    assert error is None, error
    rms = column_front_rms(result, spec)
    print("\nfpm, kernel continuity, front RMS / a:", {k: round(v, 3) for k, v in rms.items()})
    assert result.diagnostics["packing"].max() < 1.15
    assert rms["MM1952_n2eq2_a2.25in"] == pytest.approx(0.717, abs=TOLERANCE)
    assert rms["MM1952_n2eq2_a2.25in"] > MEASURED["fpm"]["MM1952_n2eq2_a2.25in"] + 0.2


def test_2to1_column_coarse_early_front(tmp_path):
    # the default-suite check: 25×50 to T = 4, FPM, against KO (pysph digitisation, T ≤ 3.1)
    spec, result, error = column_case("fpm", tmp_path, resolution=25, t_mm_end=4.0)
    assert error is None, error
    rms = column_front_rms(result, spec)
    print("\nfpm 25x50 front RMS / a:", {k: round(v, 3) for k, v in rms.items()})
    # measured: 0.299 a (MM 2.25 in 0.267, MM 1.125 in 0.261, KO DualSPHysics 0.205; 0.254 / 0.224 / 0.222 / 0.160
    # before the pressure self-coupling was reversed); the target (0.2) is missed
    assert rms["KO1996_via_pysph"] == pytest.approx(0.299, abs=TOLERANCE)
