"""How much a dam break's front RMS depends on what counts as the front (issue 11).

    NUMBA_NUM_THREADS=1 python benchmarks/front_definitions.py [--case column|square] [--method fpm] [--result DIR]

``column``: the ``dam_break`` preset as the 2:1 column of tests/validation/test_collapse_2to1.py (50
across), RMS of Z = x_front/a against each series of ``validation.COLUMN_REFERENCES``; ``square``: the
preset itself to t* = 3.3, RMS over H0 against ``front_unattributed_jaxsph`` (the series of
tests/validation/test_dam_break.py), both in ../shared/reference/dam_break_reference.csv. ``--result``
reads a result directory such a run wrote instead of running it. Four readings of "the front" of the
same frames:

- the foremost fluid particle (the preset's ``surge_front`` diagnostic, what the tests assert);
- the foremost particle with at least 1 (2) other fluid particles within 1.5 spacings (single spray
  particles ahead of the layer left out);
- the foremost particle of the largest cluster (particles linked within 1.5 spacings): the front of
  the water body, every detached droplet and broken-off piece of the tongue left out.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from fpm_core.neighbours import find_neighbours
from fpm_core.output import Result
from fpm_core.validation import COLUMN_REFERENCES, column_case, dam_break_case, dam_break_reference

LINK = 1.5  # spacings


def largest_cluster(start: np.ndarray, index: np.ndarray, n: int) -> np.ndarray:
    """Mask of the largest connected set of the neighbour graph (labels propagated to their minimum)."""
    rows = np.repeat(np.arange(n), np.diff(start))
    label = np.arange(n)
    while True:
        new = label.copy()
        np.minimum.at(new, rows, label[index])
        if np.array_equal(new, label):
            break
        label = new
    return label == np.bincount(label).argmax()


def fronts(x: np.ndarray, spacing: float) -> dict[str, float]:
    """x of the front (+ half a spacing) under each reading."""
    nb = find_neighbours(x, LINK * spacing)
    count = nb.counts
    half = 0.5 * spacing
    return {"foremost particle": x[:, 0].max() + half,
            "with >= 1 neighbour": x[count >= 1, 0].max() + half,
            "with >= 2 neighbours": x[count >= 2, 0].max() + half,
            "largest cluster": x[largest_cluster(nb.start, nb.index, len(x)), 0].max() + half}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("column", "square"), default="column")
    ap.add_argument("--method", default="fpm")
    ap.add_argument("--result", type=Path, help="a result directory of the same run (skips the run)")
    args = ap.parse_args()
    width = 12.5 if args.case == "column" else 25.0  # column_case's a; the preset's H0 = width
    if args.result is None:
        args.result = Path(tempfile.mkdtemp(prefix=f"{args.case}-"))
        run_case = column_case if args.case == "column" else dam_break_case
        error = run_case(args.method, args.result)[-1]
        if error is not None:
            print(f"the run stopped: {error}")
    result = Result.open(args.result)
    spacing = width / 50
    t_norm = result.times * np.sqrt((2.0 if args.case == "column" else 1.0) * 9.81 / width)
    by_reading: dict[str, list[float]] = {}
    for k in range(len(result.times)):
        frame = result.frame(k)
        for name, x_front in fronts(frame["position"][frame["kind"] == 0], spacing).items():
            by_reading.setdefault(name, []).append(x_front / width)
    series = dam_break_reference()
    limits = COLUMN_REFERENCES if args.case == "column" else {"front_unattributed_jaxsph": 3.3}
    print(f"{args.method}, {args.case}: RMS of the front over the column's width against each series")
    print("| front | " + " | ".join(limits) + " |")
    print("|---|" + "---|" * len(limits))
    for name, z in by_reading.items():
        cells = []
        for ref_name, limit in limits.items():
            ref = series[ref_name, "front"]
            use = (ref.t_norm > 0.0) & (ref.t_norm <= min(limit or np.inf, t_norm[-1]))
            cells.append(f"{np.sqrt(np.mean((np.interp(ref.t_norm[use], t_norm, z) - ref.value[use]) ** 2)):.3f}")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
