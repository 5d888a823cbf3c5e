"""Dam collapse, Section 5.4: the square column against the experiment's front and height histories
(``front_unattributed_jaxsph`` / ``height_unattributed_jaxsph`` in dam_break_reference.csv, the series
that match Table 1's experimental values; issue 11's decision), with Table 1 (surge front SR and water
height HT over H0) reported beside it, and the front against Martin & Moyce (1952) and Koshizuka &
Oka (1996) in their variables.

Preset defaults since issue 11: FPM 50×50, h = 1.3 dx, dt = 0.35 h/c0, δ-SPH 0.1 with the Fourtakas
hydrostatic correction, AV α = 0.2 between fluid particles only (none with the walls), tensile clamp,
free surface at coverage < 0.65 with p = 0 at the surface, hydrostatic start with mass ρΔV, and (FPM)
the reversed pressure self-coupling (``stabilisers.stable_self_coupling``). The asserts pin what we
measured, with tolerances that fail on a real change:

| t* | SR exp | SR ours (FPM) | SR paper FPM | SR Monaghan SPH | HT exp | HT ours | HT paper | HT Monaghan |
|---|---|---|---|---|---|---|---|---|
| 0.71 | 1.33 | 1.516 | 1.41 | 1.56 | 0.90 | 0.905 | 0.90 | 0.90 |
| 1.39 | 2.25 | 2.418 | 2.35 | 2.50 | 0.76 | 0.739 | 0.75 | 0.75 |
| 2.10 | 3.22 | 3.641 | 3.45 | 3.75 | 0.57 | 0.544 | 0.56 | 0.56 |
| 3.20 | 3.80 | 5.001 | 3.86 | 5.00 | 0.32 | 0.330 | 0.34 | 0.37 |

Against the histories over t* ≤ 3.3 (target ≤ 0.1 H0 each): front RMS 0.346 H0 (missed; 0.291 before the
self-coupling was reversed), height 0.017 H0 (met); SPH 0.370 and 0.017 (SR 1.489 / 2.450 / 3.660 / 5.001, HT 0.909 / 0.742 / 0.568 / 0.354). The front leads from the start (no gate in the model) and runs ahead: without the
artificial viscosity between fluid and wall particles, which acted as a bed friction, the front is
faster than before issue 11 (SR 1.478 / 2.333 / 3.379 / 4.891 then, front RMS ≈ 0.12 H0), and it
reaches the far wall (SR = 5) by t* = 3.2. Table 1: SR errors 0.186 / 0.168 / 0.421 / 1.201 against
the paper's 0.08 / 0.10 / 0.23 / 0.06, none met (before issue 11: met at 1.39 and 2.10); HT errors 0.005 /
0.021 / 0.026 / 0.010 against 0.00 / 0.01 / 0.01 / 0.02, met at 3.20 only (before issue 11: 1.39, 2.10, 3.20).
The tabulated SR_exp 3.80 at t* = 3.20 disagrees with the series that matches Table 1's other three
values (4.767 there).
"""

import numpy as np
import pytest

from fpm_core.references import dam_break_table1
from fpm_core.validation import dam_break_case, dam_break_front_history, dam_break_table, square_column_history_rms

PAPER_FPM_ERROR = {"SR": np.array([0.08, 0.10, 0.23, 0.06]), "HT": np.array([0.00, 0.01, 0.01, 0.02])}
MEASURED_FPM = {"SR": np.array([1.516, 2.418, 3.641, 5.001]), "HT": np.array([0.905, 0.739, 0.544, 0.330])}
MEASURED_SPH = {"SR": np.array([1.489, 2.450, 3.660, 5.001]), "HT": np.array([0.909, 0.742, 0.568, 0.354])}
TOLERANCE = 0.03  # of H0: a change in the scheme moves these by more (α = 0.1 vs 0.2: 0.02-0.3)


def test_dam_break_fpm_first_two_table1_times(tmp_path):
    # the representative default-suite run (~20 s): FPM to t* = 1.4
    _, result, error = dam_break_case("fpm", tmp_path, t_star_end=1.4)
    assert error is None
    ours = dam_break_table(result, times=[0.71, 1.39])
    np.testing.assert_allclose(ours["SR"], MEASURED_FPM["SR"][:2], atol=TOLERANCE)
    np.testing.assert_allclose(ours["HT"], MEASURED_FPM["HT"][:2], atol=TOLERANCE)
    table = dam_break_table1()
    sr_err = np.abs(ours["SR"] - table.SR_exp[:2])
    # the paper's FPM errors are missed at both times (0.186 > 0.08, 0.168 > 0.10): the front runs ahead
    assert np.all(sr_err > PAPER_FPM_ERROR["SR"][:2])
    history = square_column_history_rms(result, t_star_end=1.4)
    assert history["water_height"] <= 0.1  # the target for the height history


@pytest.mark.slow
def test_table1_fpm_and_sph_side_by_side_and_front_history(tmp_path):
    table = dam_break_table1()
    rows = {}
    for method, measured in (("fpm", MEASURED_FPM), ("sph", MEASURED_SPH)):
        _, result, error = dam_break_case(method, tmp_path / method, t_star_end=3.3)
        assert error is None, error
        ours = dam_break_table(result)
        rows[method] = ours, dam_break_front_history(result)
        history = square_column_history_rms(result)
        print(f"\n{method} history RMS / H0 (t* <= 3.3):", {k: round(v, 3) for k, v in history.items()})
        assert history["surge_front"] == pytest.approx(SQUARE_HISTORY_RMS[method][0], abs=TOLERANCE)
        assert history["water_height"] == pytest.approx(SQUARE_HISTORY_RMS[method][1], abs=TOLERANCE)
        np.testing.assert_allclose(ours["SR"], measured["SR"], atol=TOLERANCE)
        np.testing.assert_allclose(ours["HT"], measured["HT"], atol=TOLERANCE)
    print("\nt*    SR_exp SR_fpm SR_sph SR_paper SR_monaghan | HT_exp HT_fpm HT_sph HT_paper HT_monaghan")
    for k, t in enumerate(table.times):
        print(f"{t:4.2f}  {table.SR_exp[k]:5.2f} {rows['fpm'][0]['SR'][k]:6.3f} {rows['sph'][0]['SR'][k]:6.3f} "
              f"{table.SR_p[k]:8.2f} {table.SR_m[k]:11.2f} | {table.HT_exp[k]:6.2f} {rows['fpm'][0]['HT'][k]:6.3f} "
              f"{rows['sph'][0]['HT'][k]:6.3f} {table.HT_p[k]:8.2f} {table.HT_m[k]:11.2f}")
    fpm_sr_err = np.abs(rows["fpm"][0]["SR"] - table.SR_exp)
    met = fpm_sr_err <= PAPER_FPM_ERROR["SR"]
    np.testing.assert_array_equal(met, [False, False, False, False])  # the misses stated in the docstring
    ht_met = np.abs(rows["fpm"][0]["HT"] - table.HT_exp) <= PAPER_FPM_ERROR["HT"]
    np.testing.assert_array_equal(ht_met, [False, False, False, True])
    # whole front history, Z = SR against T = √2 t*, RMS over each reference series (n² = 2 columns)
    print("front RMS vs references:", {m: {k: round(v, 3) for k, v in r[1].items()} for m, r in rows.items()})
    for name, rms in rows["fpm"][1].items():
        assert rms == pytest.approx(FRONT_RMS_FPM[name], abs=0.05), (name, rms)


# measured RMS of Z (our SR) against each series, Z ≤ 4.5, T = √2 t*: the references are n² = 2 columns
# (twice as high as wide), so ours leads early (T < 2) and trails later, as a square column should.
# SPH: 0.155, 0.153, 0.186, 0.110.
FRONT_RMS_FPM = {"MM1952_n2eq2_a1.125in": 0.164, "MM1952_n2eq2_a2.25in": 0.156, "KO1996_via_pysph": 0.177,
                 "KO1996_via_dualsphysics": 0.110}
# front / height RMS over H0 against front_unattributed_jaxsph / height_unattributed_jaxsph, t* <= 3.3
# (target <= 0.1 each: the front misses)
SQUARE_HISTORY_RMS = {"fpm": (0.346, 0.017), "sph": (0.370, 0.017)}


# fastest fluid particle over t* 5–8 (after the far-wall impact, a nearly calm layer), over √(gH0): issue 11's
# target ≤ 2. FPM met since its pressure self-coupling is reversed (2.68 before); SPH, unchanged, misses narrowly,
# but not by a launch: its fastest is a particle thrown up by the far-wall jet at t* = 2.97 (2.26) landing in free
# fall at t* = 7.33 (docs/validation.md). With free_surface.condition "implicit" SPH gives 3.25 (a droplet's landing).
AFTER_IMPACT_FASTEST = {"fpm": 1.88, "sph": 2.14}


@pytest.mark.slow
@pytest.mark.parametrize("method", ["fpm", "sph"])
def test_no_particle_is_launched_from_the_layer_after_the_impact(method, tmp_path):
    _, result, error = dam_break_case(method, tmp_path, t_star_end=8.0)
    assert error is None, error
    d = result.diagnostics
    late = (d["t_star"] >= 5.0) & (d["t_star"] <= 8.0)
    fastest = d["max_speed"][late].max() / np.sqrt(9.81 * 25.0)
    print(f"\n{method}: fastest particle over t* 5-8: {fastest:.2f} sqrt(g H0)")
    assert fastest == pytest.approx(AFTER_IMPACT_FASTEST[method], abs=0.25)
    if method == "fpm":
        assert fastest <= 2.0
