"""SPH (or FPM) still water under changed free-surface physics, with the dam break's fastest particle (issue 11).

    NUMBA_NUM_THREADS=1 python benchmarks/still_water_variants.py VARIANT [VARIANT ...] [--method sph]
        [--t-star 100] [--dam-break]

A variant is the preset's physics with changes joined by "+": ``preset``, ``implicit`` (the implicit surface
condition), ``antuono`` (δ-SPH's Antuono correction; FPM/CSPM), ``wendland`` (Wendland C2 kernel), ``h=1.1``
(h over dx), ``delta=0.05`` (δ-SPH δ), ``alpha=0.1``
(artificial viscosity α), e.g. ``implicit+delta=0.02``. Each is run on the ``still_water`` preset (40×20) to
t* = --t-star and measured as tests/validation/test_still_water.py does (level drift, floor pressure, speed
in the last frame, packing), plus the fastest particle after t* = 20 and the level every 10 t*; with
``--dam-break`` also on the ``dam_break`` preset to t* = 8: the fastest fluid particle over t* 5–8 (target
≤ 2 √(gH0)).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from fpm_core.presets import preset
from fpm_core.solver import RunError
from fpm_core.spec import CaseSpec
from fpm_core.validation import _surface_level, run_measured, still_water_measures


def changed(spec: CaseSpec, variant: str) -> CaseSpec:
    """``spec`` with the variant's changes (module docstring)."""
    disc, stab, surface = spec.discretisation, spec.stabilisers, spec.free_surface
    for change in variant.split("+"):
        key, _, value = change.partition("=")
        if key == "preset":
            continue
        if key == "implicit":
            surface = surface.model_copy(update={"condition": "implicit"})
        elif key == "antuono":
            stab = stab.model_copy(update={"delta_sph": stab.delta_sph.model_copy(update={"correction": "antuono"})})
        elif key == "wendland":
            disc = disc.model_copy(update={"kernel": "wendland_c2"})
        elif key == "h":
            disc = disc.model_copy(update={"h_over_dx": float(value)})
        elif key == "delta":
            stab = stab.model_copy(update={"delta_sph": stab.delta_sph.model_copy(update={"delta": float(value)})})
        elif key == "alpha":
            stab = stab.model_copy(update={"artificial_viscosity": stab.artificial_viscosity.model_copy(
                update={"alpha": float(value)})})
        else:
            raise SystemExit(f"unknown change {change!r} (see the module docstring)")
    tree = spec.model_copy(update={"discretisation": disc, "stabilisers": stab, "free_surface": surface})
    return CaseSpec.model_validate(tree.model_dump())


def still_water_row(method: str, variant: str, t_star: float) -> str:
    base = preset("still_water", method=method)
    scale = base.output.measures[-1].scale
    spec = changed(base.model_copy(update={
        "time": base.time.model_copy(update={"t_end": t_star * scale}),
        "output": base.output.model_copy(update={"fields": [*base.output.fields, "volume"]})}), variant)
    result, _ = run_measured(spec, Path(tempfile.mkdtemp(prefix="still-water-")))
    m = still_water_measures(result, spec)
    dx, depth = spec.geometry.fluid[0].spacing, spec.geometry.fluid[0].size[1]
    start = _surface_level(result.frame(0), dx)
    d = result.diagnostics
    every = max(1, int(round(10.0 / (d["t_star"][1] - d["t_star"][0]))))
    levels = " ".join(f"{100 * (_surface_level(result.frame(k), dx) - start) / depth:+.2f}"
                      for k in range(0, len(result.times), every))
    late = d["t_star"] > 20.0
    return (f"| {variant} | {100 * m.level_drift:+.2f} % | {m.floor_pressure:.4f} | {m.max_speed:.1e} | "
            f"{d['max_speed'][late].max() / np.sqrt(9.81 * depth):.1e} | {100 * m.packing:.2f} % | {levels} |")


def dam_break_fastest(method: str, variant: str) -> str:
    base = preset("dam_break", method=method)
    scale = base.output.measures[-1].scale
    spec = changed(base.model_copy(update={"time": base.time.model_copy(update={"t_end": 8.0 * scale}),
                                           "output": base.output.model_copy(update={"vtu": False})}), variant)
    try:
        result, _ = run_measured(spec, Path(tempfile.mkdtemp(prefix="dam-break-")))
    except RunError as err:
        return f"stopped: {err}"
    d = result.diagnostics
    late = (d["t_star"] >= 5.0) & (d["t_star"] <= 8.0)
    return f"{d['max_speed'][late].max() / np.sqrt(9.81 * 25.0):.2f} √(gH0)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variants", nargs="+")
    ap.add_argument("--method", default="sph")
    ap.add_argument("--t-star", type=float, default=100.0)
    ap.add_argument("--dam-break", action="store_true")
    args = ap.parse_args()
    print(f"{args.method} still water 40×20 to t* = {args.t_star:g}")
    print("| variant | level drift | floor p / ρ0gH | speed, last frame / √(gH) | fastest after t* 20 | packing | "
          "level every 10 t* (% H) |")
    print("|---|---|---|---|---|---|---|")
    for variant in args.variants:
        print(still_water_row(args.method, variant, args.t_star), flush=True)
    if args.dam_break:
        for variant in args.variants:
            print(f"dam break, {variant}: fastest fluid particle over t* 5-8 {dam_break_fastest(args.method, variant)}",
                  flush=True)


if __name__ == "__main__":
    main()
