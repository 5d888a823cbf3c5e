"""Why FPM particles clump in thin layers (issue 11): packing under changed physics, on a built scene and the 2:1 column.

    NUMBA_NUM_THREADS=1 python benchmarks/thin_layer_packing.py layer VARIANT [VARIANT ...] [--t-end 4]
    NUMBA_NUM_THREADS=1 python benchmarks/thin_layer_packing.py column VARIANT [VARIANT ...] [--resolution 25]
        [--t-mm 4]

A variant is a method (``fpm``, ``cspm``, ``sph``) and the preset physics with changes joined by "+":
``kernel`` (``discretisation.continuity = "kernel"``), ``no-delta``, ``delta=0.02``, ``no-clamp``,
``no-self-coupling``, ``no-av``, ``no-surface``, ``no-wall-force``, ``shift=2`` (particle shifting A, interior only), ``shift-tangential=2`` (also at the surface, along it),
``difference-p`` (SPH with the difference-form ∇p), ``wall-alpha=0.1`` (AV with the walls), e.g.
``fpm+kernel+shift=2``.

``layer``: ``validation.sliding_layer`` (four rows sliding along a periodic bed with a velocity wave, the dam
break's physics at its scale); prints the largest number density Σ_j W_ij ΔV_j⁰ (physics.number_density; 1 on the start lattice) every
0.5 s. ``column``: the ``dam_break`` preset as the 2:1 column (validation.column_case's geometry) to
T = --t-mm; prints the front RMS against each series, the largest packing diagnostic and, in the last frame,
the particles with Σ W ΔV⁰ > 1.1 and those with a neighbour closer than dx/2.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from fpm_core.neighbours import find_neighbours
from fpm_core.physics import number_density
from fpm_core.presets import preset
from fpm_core.scene import build_scene
from fpm_core.solver import FlowSolver, RunError
from fpm_core.spec import CaseSpec, DeltaSPH, ParticleShifting
from fpm_core.timestep import resolve_time_step
from fpm_core.output import Result
from fpm_core.validation import column_front_rms, largest_number_density, run_measured, sliding_layer

A = 12.5  # the 2:1 column's width (validation.column_case)


def changed(spec: CaseSpec, changes: list[str]) -> CaseSpec:
    """``spec`` with the variant's changes (module docstring)."""
    st, d, update = spec.stabilisers, spec.discretisation, {}
    for c in changes:
        if c == "kernel":
            d = d.model_copy(update={"continuity": "kernel"})
        elif c == "no-delta":
            st = st.model_copy(update={"delta_sph": None})
        elif c.startswith("delta="):
            st = st.model_copy(update={"delta_sph": DeltaSPH(delta=float(c[6:]), correction="fourtakas")})
        elif c == "no-clamp":
            st = st.model_copy(update={"tensile_clamp": False})
        elif c == "no-self-coupling":
            st = st.model_copy(update={"stable_self_coupling": False})
        elif c == "no-av":
            st = st.model_copy(update={"artificial_viscosity": None})
        elif c.startswith("shift="):
            st = st.model_copy(update={"particle_shifting": ParticleShifting(strength=float(c[6:]))})
        elif c.startswith("shift-tangential="):
            st = st.model_copy(update={"particle_shifting": ParticleShifting(strength=float(c[17:]),
                                                                             surface="tangential")})
        elif c == "no-surface":
            update["free_surface"] = None
        elif c.startswith("wall-alpha="):
            st = st.model_copy(update={"artificial_viscosity": st.artificial_viscosity.model_copy(
                update={"wall_alpha": float(c[11:])})})
        elif c == "difference-p":
            d = d.model_copy(update={"sph_pressure": "difference"})
        elif c == "no-wall-force":
            update["wall_force"] = None
        else:
            raise SystemExit(f"unknown change {c!r}")
    changed_spec = spec.model_copy(update={"stabilisers": st, "discretisation": d, **update})
    return CaseSpec.model_validate(changed_spec.model_dump())  # a change that does not apply is refused


def run_layer(variant: str, t_end: float) -> str:
    method, *changes = variant.split("+")
    spec = changed(sliding_layer(method, t_end=t_end), changes)
    scene = build_scene(spec)
    solver = FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
    cells, mark, outcome = [], 0.5, ""
    try:
        while solver.t < t_end - 0.5 * solver.dt:
            solver.step()
            solver.check()
            solver.check_walls()
            if solver.t >= mark - 0.5 * solver.dt:
                cells.append(f"{largest_number_density(solver):.3f}")
                mark += 0.5
    except RunError as err:
        outcome = f" (stopped at t = {solver.t:.2f} s: {err.reason})"
    return f"| {variant} | " + " | ".join(cells) + f" |{outcome}"


def run_column(variant: str, resolution: int, t_mm: float) -> str:
    method, *changes = variant.split("+")
    base = preset("dam_break", method=method, resolution=resolution, width=A, height=2.0 * A, tank_length=16.0 * A,
                  t_end=t_mm / np.sqrt(2.0 * 9.81 / A))
    spec = changed(base, changes)
    out = Path(tempfile.mkdtemp(prefix="column-"))
    outcome = ""
    try:
        result, _ = run_measured(spec, out)
    except RunError as err:
        result, outcome = Result.open(out), f" stopped at T = {err.t * np.sqrt(2.0 * 9.81 / A):.2f}: {err.reason}"
    rms = " / ".join(f"{v:.3f}" for v in column_front_rms(result, spec).values())
    frame = result.frame(len(result.times) - 1)
    x, fluid = frame["position"], frame["kind"] == 0
    nf, dx = int(fluid.sum()), A / resolution
    h = np.full(len(x), spec.discretisation.h_over_dx * dx)
    nb = find_neighbours(x, 2.0 * h[0])
    n = np.empty(nf)
    number_density(x, np.zeros(2), nb.start, nb.index, np.full(len(x), dx * dx), h, 0, np.zeros(nf, dtype=bool), nf, n)
    close = 0
    for i in range(nf):
        j = nb.index[nb.start[i]:nb.start[i + 1]]
        close += bool(j.size) and np.hypot(*(x[j] - x[i]).T).min() < 0.5 * dx
    return (f"| {variant} | {rms} | {result.diagnostics['packing'].max():.3f} | {(n > 1.1).sum()} of {nf} | "
            f"{close} |{outcome}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", choices=("layer", "column"))
    ap.add_argument("variants", nargs="+")
    ap.add_argument("--t-end", type=float, default=4.0, help="layer: s")
    ap.add_argument("--resolution", type=int, default=25, help="column: particles across its width")
    ap.add_argument("--t-mm", type=float, default=4.0, help="column: T = t √(2g/a) at the end")
    args = ap.parse_args()
    if args.case == "layer":
        print("| variant | " + " | ".join(f"t = {0.5 * k:g} s" for k in range(1, int(2 * args.t_end) + 1)) + " |")
        for v in args.variants:
            print(run_layer(v, args.t_end), flush=True)
    else:
        print("| variant | RMS MM 2.25 in / MM 1.125 in / KO pysph / KO DualSPHysics | packing max | Σ W ΔV⁰ > 1.1 "
              "(last frame) | neighbour < dx/2 |")
        for v in args.variants:
            print(run_column(v, args.resolution, args.t_mm), flush=True)


if __name__ == "__main__":
    main()
