"""The speed-vs-error study writes a table, a CSV and a Pareto plot from real runs."""

import csv

from fpm_core.report import speed_vs_error


def test_small_study(tmp_path):
    summary = speed_vs_error(tmp_path, cases=(("poiseuille", 0.1), ("cavity", 1.0)), methods=("fpm", "fpm-dl", "sph"),
                             channel_resolutions=(10, 20), cavity_resolutions=(10,), progress=lambda *_: None)
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert len(rows) == 3 * 2 + 3
    assert (tmp_path / "pareto.png").stat().st_size > 10_000
    text = summary.read_text()
    assert "Observed order" in text and "| poiseuille | fpm | 20 |" in text
    pois = {(r["method"], int(r["resolution"])): float(r["max_error_pct"]) for r in rows if r["case"] == "poiseuille"}
    assert pois[("fpm", 20)] < pois[("fpm", 10)] / 3  # second order: measured 4.5 % -> 1.1 %
    assert pois[("sph", 20)] > pois[("fpm", 20)]
    assert pois[("fpm-dl", 20)] < pois[("fpm", 20)] / 3  # the direct Laplacian: exact on the parabola
    for r in rows:  # errors in % in both files: the CSV's, rounded, are the summary's
        if r["max_error_pct"] != "nan":
            assert f"| {float(r['max_error_pct']):.3f} | {float(r['rms_error_pct']):.3f} |" in text, r
            assert 0 < float(r["rms_error_pct"]) <= float(r["max_error_pct"]), r


def test_taylor_green_study_point(tmp_path):
    # the optional case, at its coarsest (10 × 10, 728 steps): measured max |v − v_exact| 83 %, RMS 35 % of the
    # peak with the direct Laplacian (50 × 50: L1 0.14 %, tests/validation/test_taylor_green.py)
    summary = speed_vs_error(tmp_path, cases=(("taylor_green", 100.0),), methods=("fpm-dl",),
                             vortex_resolutions=(10,), progress=lambda *_: None)
    (row,) = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert row["case"] == "taylor_green" and int(row["steps"]) == 728
    assert 0.0 < float(row["rms_error_pct"]) < float(row["max_error_pct"]) < 100.0
    assert "| taylor_green | fpm-dl | 10 |" in summary.read_text()
