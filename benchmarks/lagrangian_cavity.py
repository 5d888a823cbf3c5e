"""The Lagrangian cavity (issue 12): the preset's moving-particle defaults and the variants of docs/validation.md.

    NUMBA_NUM_THREADS=1 python benchmarks/lagrangian_cavity.py --resolution 64 --lid-times 10 --every 0.04 \
        [--variant NAME ...] [--rows 1] [--out /tmp/lagrangian_cavity] [--read-back | --resume]

Runs ``cavity(re=100, frame="lagrangian")`` (``defaults``; ``no_bulk_viscosity``: the preset before its bulk
viscosity) with the changes ``--variant`` names, applied in turn, writing a
frame every ``--every`` lid times L/U, and prints a row every ``--rows`` L/U: the max centreline deviation
from the converged FD solution (cavity_fd_reference.csv, % of the lid speed; the velocity probed with FPM at
the reference's points, validation.cavity_profiles) of that frame and of the profiles averaged over the
frames since the row before (validation.cavity_profiles_averaged), the max change of each since the row
before (steady when it falls below ~0.5 % per L/U), the max |ρ/ρ0 − 1|, the mean ρ/ρ0 − 1 and the packing
(mean number density over its start); or where the run stopped. Then the steadiness of the last 2 L/U
(validation.cavity_steadiness, every variant probed with h = 1.3 dx): the max change of the profiles over
one L/U, the frame-to-frame swing of the max deviation, and the deviations. ``--read-back`` prints the table of an
earlier run in ``--out``; ``--resume`` continues it from its last checkpoint (the same frames as one run).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fpm_core import RunError, run
from fpm_core.output import Result
from fpm_core.presets import preset
from fpm_core.spec import ArtificialViscosity, DeltaSPH, RepulsiveForce, Stabilisers, TransportVelocity
from fpm_core.timestep import sound_speed
from fpm_core.validation import (
    PROBE_H_OVER_DX,
    STEADY_CHANGE,
    cavity_errors,
    cavity_profiles,
    cavity_profiles_averaged,
    cavity_steadiness,
)

RE = 100.0
LID_TIME = 0.01  # s: the 1 mm cavity's side over the lid speed 0.1 m/s at Re 100


def _update(spec, part, **changes):
    return spec.model_copy(update={part: getattr(spec, part).model_copy(update=changes)})


def _walls(spec, change):
    return spec.model_copy(update={"geometry": spec.geometry.model_copy(
        update={"walls": [change(w) for w in spec.geometry.walls]})})


def change(name: str, spec, resolution: int, t_end: float):
    """``spec`` with one change (see VARIANTS)."""
    dx, side = 1e-3 / resolution, 1e-3
    if name == "paper_frame":  # the earlier preset: single wall rows, resting corners, blend 0.5, no stabilisers
        single = preset("cavity", re=RE, resolution=resolution, t_end=t_end)
        spec = _update(single, "discretisation", frame="lagrangian")
        spec = spec.model_copy(update={"wall_force": RepulsiveForce(strength=(10.0 * 0.1) ** 2, cutoff=0.5 * dx)})
    elif name == "previous_preset":  # before issue 12's third pass: continuity ρ, δ-SPH 0.1, wall force from dx
        spec = _walls(spec, lambda w: w.model_copy(update={"slip": "no_slip"}))
        spec = _update(spec, "discretisation", density="continuity", sph_pressure="difference", h_over_dx=1.1)
        lid = spec.geometry.walls[-1].velocity[0]
        spec = spec.model_copy(update={"wall_force": RepulsiveForce(strength=(10.0 * lid) ** 2, cutoff=dx),
                                       "stabilisers": Stabilisers(delta_sph=DeltaSPH(delta=0.1, correction="none"))})
    elif name == "no_transport_velocity":
        spec = _update(spec, "discretisation", transport_velocity=None)
    elif name in ("background_pressure_x2", "background_pressure_half"):
        factor = 2.0 if name.endswith("x2") else 0.5
        spec = _update(spec, "discretisation", transport_velocity=TransportVelocity(
            background_pressure=factor * spec.fluid.rho0 * sound_speed(spec) ** 2))
    elif name == "no_delta_sph":
        spec = _update(spec, "stabilisers", delta_sph=None)
    elif name == "wall_force_half_dx":
        spec = _update(spec, "wall_force", cutoff=0.5 * dx)
    elif name == "extrapolated_wall_velocity":
        spec = _walls(spec, lambda w: w.model_copy(update={"slip": "no_slip_extrapolated"}))
    elif name == "resting_lid_corners":
        spec = _walls(spec, lambda w: w.model_copy(update={"velocity": (0.0, 0.0)})
                      if w.start[1] > side and (w.end[0] <= 0.0 or w.start[0] >= side) else w)
    elif name == "summation_density":  # Adami et al. 2013: ρ from the positions every step (δ-SPH does not apply)
        spec = _update(_update(spec, "discretisation", density="summation"), "stabilisers", delta_sph=None)
    elif name == "sph":  # the symmetric SPH momentum, the form Adami et al. use
        spec = _update(spec, "discretisation", method="sph", sph_pressure="symmetric")
    elif name == "no_wall_force":
        spec = spec.model_copy(update={"wall_force": None})
    elif name in ("wendland_c2", "wendland_c4"):  # the kernel (h kept)
        spec = _update(spec, "discretisation", kernel=name)
    elif name == "artificial_viscosity":  # Monaghan's α = 0.02 between fluid particles (damps the acoustic noise)
        spec = _update(spec, "stabilisers", artificial_viscosity=ArtificialViscosity(alpha=0.02))
    elif name == "no_bulk_viscosity":  # the preset before the bulk viscosity (issue 12, fifth pass)
        spec = _update(spec, "stabilisers", bulk_viscosity=0.0)
    elif name in ("bulk_viscosity", "bulk_viscosity_x2", "bulk_viscosity_x4"):  # ζ/ρ = 0.5, 1 (the preset's) or 2 c h
        factor = {"bulk_viscosity": 0.5, "bulk_viscosity_x2": 1.0, "bulk_viscosity_x4": 2.0}[name]
        h = spec.discretisation.h_over_dx * side / resolution
        spec = _update(spec, "stabilisers", bulk_viscosity=factor * sound_speed(spec) * h)
    elif name == "dt_half":
        spec = _update(spec, "time", dt=spec.time.dt / 2.0)
    elif name == "adami_dt":  # 0.25 h/(c + U) (Adami et al. 2013, c = 10 U) instead of 0.25 h/c
        spec = _update(spec, "time", dt=spec.time.dt / 1.1)
    elif name in ("sound_speed_x2", "sound_speed_half"):  # c = 20 U (δ = 1/4 %) or 5 U (δ = 4 %), dt with it
        factor = 2.0 if name.endswith("x2") else 0.5
        estimate = spec.eos.sound_speed
        sound = estimate.model_copy(update={"density_variation": estimate.density_variation / factor**2})
        spec = _update(_update(spec, "eos", sound_speed=sound), "time", dt=spec.time.dt / factor)
    elif name in ("h_1.1", "h_1.3", "h_1.5"):  # h = 1.1, 1.3 or 1.5 dx (three wall rows fill 2h ≤ 3 dx), dt kept
        spec = _update(spec, "discretisation", h_over_dx=float(name[2:]))
    elif name != "defaults":
        raise ValueError(f"unknown variant {name!r}: one of {', '.join(VARIANTS)}")
    return spec


VARIANTS = ("defaults", "previous_preset", "paper_frame", "no_transport_velocity", "background_pressure_x2",
            "no_delta_sph", "wall_force_half_dx", "extrapolated_wall_velocity", "resting_lid_corners",
            "summation_density", "sph", "no_wall_force", "adami_dt", "sound_speed_x2", "h_1.1", "h_1.3", "h_1.5",
            "background_pressure_half", "wendland_c2", "wendland_c4", "dt_half", "artificial_viscosity",
            "sound_speed_half", "bulk_viscosity", "bulk_viscosity_x2",
            "bulk_viscosity_x4", "no_bulk_viscosity")


def variant(names, resolution: int, t_end: float):
    """The preset's Lagrangian cavity at Re 100 with each named change applied in turn."""
    spec = preset("cavity", re=RE, resolution=resolution, t_end=t_end, frame="lagrangian")
    for name in names:
        spec = change(name, spec, resolution, t_end)
    return type(spec).model_validate(spec.model_dump())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--resolution", type=int, default=32)
    p.add_argument("--lid-times", type=float, default=12.0, help="t_end in L/U")
    p.add_argument("--every", type=float, default=1.0, help="L/U between frames")
    p.add_argument("--rows", type=float, default=1.0, help="L/U between table rows (a multiple of --every)")
    p.add_argument("--variant", choices=VARIANTS, nargs="+", default=["defaults"], help="changes, applied in turn")
    p.add_argument("--out", type=Path, default=Path("/tmp/lagrangian_cavity"))
    p.add_argument("--read-back", action="store_true", help="print the table of an earlier run in --out")
    p.add_argument("--resume", action="store_true", help="continue an earlier run in --out to a later --lid-times")
    args = p.parse_args()
    spec = variant(args.variant, args.resolution, args.lid_times * LID_TIME)
    spec = _update(spec, "output", vtu=False, every=max(1, round(args.every * LID_TIME / spec.time.dt)),
                   fields=["density", "pressure", "kind", "volume"])
    label = "+".join(args.variant)
    out = args.out / f"{label}_{args.resolution}"
    status = "read back"
    if not args.read_back:
        try:
            run(spec, out, resume=args.resume)
            status = "ran"
        except RunError as err:
            status = f"stopped: {err}"
    result = Result.open(out)
    print(f"{label}, {args.resolution}²: {status}")
    print(table(result, spec, args.rows))
    if result.times[-1] >= spec.time.t_end - spec.time.dt:  # the run got there (not stopped)
        print(steadiness_line(cavity_steadiness(result, spec), result.times[-1] / LID_TIME))


def steadiness_line(s: dict, lid_times: float) -> str:
    """validation.cavity_steadiness over the last 2 L/U, in % of U (probe h = PROBE_H_OVER_DX dx for every variant)."""
    return (f"last 2 L/U to {lid_times:.2f} ({s['frames']} frames, probe h = {PROBE_H_OVER_DX:g} dx): change per L/U "
            f"{100 * s['change']:.2f} % (steady ≤ {100 * STEADY_CHANGE:g} %), swing of the max deviation "
            f"{100 * s['swing']:.2f} %, worst frame {100 * s['worst']:.2f} %, last frame u {100 * s['u']:.2f} / "
            f"v {100 * s['v']:.2f} %, averaged u {100 * s['u_averaged']:.2f} / v {100 * s['v_averaged']:.2f} %")


def table(result: Result, spec, rows: float) -> str:
    """A row every ``rows`` L/U: the centreline deviation of that frame and of the profiles averaged over the
    frames since the row before, the max change of each since the row before, and the density and packing."""
    frames = range(1, len(result.times))
    lid_times = result.times / LID_TIME
    lines = ["| L/U | u % | v % | change % | averaged u % | averaged v % | averaged change % | max dev ρ/ρ0 | "
             "mean ρ/ρ0 − 1 | packing |", "|---|---|---|---|---|---|---|---|---|---|"]
    block = np.floor((lid_times + 0.5 * lid_times[1]) / rows)  # a row at the frame nearest each multiple of ``rows``
    row_frames = [k for k in frames if block[k] > block[k - 1]]
    before, before_mean, last = None, None, 0
    for k in row_frames:
        window = range(last + 1, k + 1)
        now, mean = cavity_profiles(result, spec, k), cavity_profiles_averaged(result, spec, window)
        change = "" if before is None else f"{100 * _max_change(now, before):.2f}"
        mean_change = "" if before_mean is None else f"{100 * _max_change(mean, before_mean):.2f}"
        e, m = cavity_errors(result, spec, k), cavity_errors(result, spec, averaged_over=window)
        frame = result.frame(k)
        rho = frame["density"][frame["kind"] == 0].mean() / spec.fluid.rho0 - 1.0
        lines.append(f"| {lid_times[k]:.2f} | {100 * e['u_vertical_centreline']:.2f} | "
                     f"{100 * e['v_horizontal_centreline']:.2f} | {change} | {100 * m['u_vertical_centreline']:.2f} | "
                     f"{100 * m['v_horizontal_centreline']:.2f} | {mean_change} | "
                     f"{result.diagnostics['max_density_deviation'][k]:.3f} | {100 * rho:+.2f} % | "
                     f"{result.diagnostics['packing'][k]:.3f} |")
        before, before_mean, last = now, mean, k
    return "\n".join(lines)


def _max_change(profiles, before) -> float:
    return max(float(np.abs(profiles[p][1] - before[p][1]).max()) for p in profiles)


if __name__ == "__main__":
    main()
