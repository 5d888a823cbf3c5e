"""Measured accuracy against independent references (Figs. 3–7 and 9, Table 1 of the paper).

Errors are maxima over fluid particles (channel flows) or centreline points (cavity), as a
fraction of the velocity scale: the steady peak F l²/(8ν) for Poiseuille, the plate speed
V0 for Couette, the lid speed for the cavity. Channel results are compared with the Morris
et al. (1997) series *at the same time* (at 0.5 s the flow is still ~0.7 % from steady).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .operators import probe
from .output import Result
from .physics import number_density
from .presets import COURANT_FREE_SURFACE, H_OVER_DX_FREE_SURFACE, free_surface_case, preset
from .references import (
    CAVITY_PROFILES,
    cavity_reference,
    couette_series,
    dam_break_reference,
    dam_break_table1,
    elliptical_drop_axes,
    ghia_reference,
    poiseuille_series,
    taylor_green_velocity,
)
from .solver import RunError, run
from .spec import CaseSpec, FluidBlock, FreeSurface, Stabilisers, WallSegment

CHANNEL_TIMES = (0.01, 0.1, 0.5)


@dataclass(frozen=True)
class ProfileError:
    case: str
    method: str
    resolution: int
    t: float
    max_error: float  # fraction of the velocity scale
    rms_error: float
    wall_s: float
    particles: int
    steps: int


def _channel(spec: CaseSpec):
    walls = spec.geometry.walls
    width = walls[1].start[1] - walls[0].start[1]
    return width, spec.fluid.nu, spec.body_force[0], walls[1].velocity[0]


def channel_reference(spec: CaseSpec, y: np.ndarray, t: float) -> tuple[np.ndarray, float]:
    """Series solution u(y, t) for a Poiseuille or Couette spec, and its velocity scale."""
    width, nu, force, top = _channel(spec)
    if force:
        return poiseuille_series(y, t, force=force, nu=nu, width=width), force * width**2 / (8.0 * nu)
    return couette_series(y, t, wall_speed=top, nu=nu, width=width), top


def frame_at(result: Result, t: float) -> int:
    i = int(np.argmin(np.abs(result.times - t)))
    if not np.isclose(result.times[i], t, rtol=1e-6, atol=1e-12):
        raise ValueError(f"no frame at t = {t} s (nearest {result.times[i]})")
    return i


def channel_errors(result: Result, spec: CaseSpec, times=CHANNEL_TIMES) -> list[tuple[float, float, float]]:
    """(t, max error, RMS error) of u over the fluid particles against the series, per time."""
    out = []
    for t in times:
        frame = result.frame(frame_at(result, t))
        fluid = frame["kind"] == 0
        y, u = frame["position"][fluid, 1], frame["velocity"][fluid, 0]
        ref, scale = channel_reference(spec, y, t)
        err = np.abs(u - ref) / scale
        out.append((t, float(err.max()), float(np.sqrt(np.mean(err**2)))))
    return out


def _cavity(spec: CaseSpec) -> tuple[float, float, float]:
    """Side, lid speed and Reynolds number of a cavity spec (bottom wall first, lid last)."""
    side = spec.geometry.walls[0].end[0] - spec.geometry.walls[0].start[0]
    lid = spec.geometry.walls[-1].velocity[0]
    return side, lid, round(lid * side / spec.fluid.nu, 6)


def centreline_profiles(position, volume, velocity, h: float, side: float, lid: float, re: float,
                        reference=cavity_reference) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The centreline profiles of any code's particles (position m, volume m², velocity m/s; fluid and walls),
    probed with FPM (Eq. 10, cubic spline, smoothing length h in m) at the reference's inner coordinates:
    u on x = side/2 and v on y = side/2, as fractions of the lid speed, against coordinates in units of side."""
    out = {}
    for component, profile in enumerate(CAVITY_PROFILES):
        coord, _ = reference(re, profile)
        inner = (coord > 0.0) & (coord < 1.0)
        c = coord[inner]
        pts = np.column_stack([np.full_like(c, 0.5), c]) if component == 0 else np.column_stack([c, np.full_like(c, 0.5)])
        value, _ = probe(position, volume, velocity[:, component], h, pts * side)
        out[profile] = (c, value / lid)
    return out


def cavity_profiles(result: Result, spec: CaseSpec, i: int = -1, reference=cavity_reference,
                    h_over_dx: float | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Our centreline profiles at frame i, probed with FPM at the reference's coordinates (smoothing length
    h_over_dx spacings; None: the spec's)."""
    side, lid, re = _cavity(spec)
    frame = result.frame(i)
    h = (h_over_dx or spec.discretisation.h_over_dx) * side / spec.geometry.fluid[0].counts[0]
    return centreline_profiles(frame["position"], frame["volume"], frame["velocity"], h, side, lid, re, reference)


STEADY_CHANGE = 0.005
"""A steady centreline: no point of either profile changes by more than 0.5 % of the lid speed over one lid
time L/U (issue 12's brief; 1/6 of the 3 % accuracy target, so that the state measured is the converged one to
well inside it)."""
PROBE_H_OVER_DX = 1.3
"""The probe's smoothing length, in spacings, when cavity variants or codes are compared (the Lagrangian
preset's h): one measuring instrument for every kernel, h and code."""


def profile_steadiness(times: np.ndarray, profiles: Sequence[dict], lid_time: float, re: float,
                       reference=cavity_reference, window: float = 2.0) -> dict[str, float]:
    """Steadiness and accuracy of a run's centreline profiles (one ``centreline_profiles`` dict per frame, at
    ``times`` in s) over its last ``window`` lid times.

    ``change``: the largest |profile(t) − profile(t − L/U)| over every point of both profiles and every frame
    of the last window − 1 lid times (against the frame nearest one lid time before; fraction of U);
    ``swing``: max − min over the window's frames of the frame's max deviation from the reference (u and v
    profiles together); ``worst``: that max; ``u``, ``v``: the last frame's max deviation per profile;
    ``u_averaged``, ``v_averaged``: those of the profiles averaged over the window's frames."""
    times = np.asarray(times, dtype=float)
    in_window = np.flatnonzero(times >= times[-1] - window * lid_time - 1e-9 * lid_time)
    change = 0.0
    for k in in_window:
        if times[k] < times[-1] - (window - 1.0) * lid_time - 1e-9 * lid_time:
            continue
        before = int(np.argmin(np.abs(times - (times[k] - lid_time))))
        change = max(change, max(float(np.abs(profiles[k][p][1] - profiles[before][p][1]).max())
                                 for p in profiles[k]))
    deviations = [_profile_deviations(profiles[k], re, reference) for k in in_window]
    worst = [max(d.values()) for d in deviations]
    mean = {p: (profiles[-1][p][0], np.mean([profiles[k][p][1] for k in in_window], axis=0)) for p in profiles[-1]}
    averaged = _profile_deviations(mean, re, reference)
    u, v = CAVITY_PROFILES
    return {"change": change, "swing": max(worst) - min(worst), "worst": max(worst),
            "u": deviations[-1][u], "v": deviations[-1][v], "u_averaged": averaged[u], "v_averaged": averaged[v],
            "frames": len(in_window)}


def _profile_deviations(profiles: dict, re: float, reference) -> dict[str, float]:
    """Max |profile − reference| per profile (fraction of the lid speed)."""
    out = {}
    for profile, (coord, ours) in profiles.items():
        ref_c, ref_v = reference(re, profile)
        out[profile] = float(np.abs(ours - np.interp(coord, ref_c, ref_v)).max())
    return out


def cavity_steadiness(result: Result, spec: CaseSpec, window: float = 2.0,
                      h_over_dx: float = PROBE_H_OVER_DX) -> dict[str, float]:
    """:func:`profile_steadiness` of a cavity run's frames (probed at h_over_dx spacings), per lid time side/U."""
    side, lid, re = _cavity(spec)
    first = int(np.searchsorted(result.times, result.times[-1] - window * side / lid * (1.0 + 1e-9)))
    frames = range(max(first, 0), len(result.times))
    profiles = [cavity_profiles(result, spec, k, h_over_dx=h_over_dx) for k in frames]
    return profile_steadiness(result.times[frames.start:], profiles, side / lid, re, window=window)


def cavity_profiles_averaged(result: Result, spec: CaseSpec, frames: Sequence[int],
                             reference=cavity_reference) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The profiles of :func:`cavity_profiles` averaged over the frames ``frames`` (their time mean, for a field
    that fluctuates about a steady state: the Lagrangian cavity)."""
    each = [cavity_profiles(result, spec, k, reference) for k in frames]
    return {p: (each[0][p][0], np.mean([e[p][1] for e in each], axis=0)) for p in each[0]}


GHIA_ODD_POINTS = {400.0: ("v_horizontal_centreline", 0.9063)}
"""Ghia's Re 400 v(x = 0.9063) = −0.238 does not lie smoothly between its neighbours (−0.450 at
0.8594, −0.229 at 0.9453): errors are reported with and without it (reference_data/README.md)."""


def cavity_deviations(result: Result, spec: CaseSpec, i: int = -1, reference=cavity_reference,
                      skip: tuple[tuple[str, float], ...] = (),
                      averaged_over: Sequence[int] | None = None) -> dict[str, np.ndarray]:
    """|ours − reference| (fraction of the lid speed) at each inner point of each centreline
    profile (reference: the converged FD solution, or e.g. :func:`~fpm_core.references.ghia_reference`),
    leaving out the reference points ``skip`` ((profile, coordinate) pairs, e.g. GHIA_ODD_POINTS); of frame
    ``i``, or of the profiles averaged over the frames ``averaged_over`` (:func:`cavity_profiles_averaged`)."""
    re = _cavity(spec)[2]
    out = {}
    profiles = cavity_profiles(result, spec, i, reference) if averaged_over is None else \
        cavity_profiles_averaged(result, spec, averaged_over, reference)
    for profile, (coord, ours) in profiles.items():
        ref_c, ref_v = reference(re, profile)
        keep = np.ones(len(coord), dtype=bool)
        for name, c in skip:
            if name == profile:
                keep &= ~np.isclose(coord, c, atol=1e-4)
        out[profile] = np.abs(ours - np.interp(coord, ref_c, ref_v))[keep]
    return out


def cavity_errors(result: Result, spec: CaseSpec, i: int = -1, reference=cavity_reference,
                  skip: tuple[tuple[str, float], ...] = (), averaged_over: Sequence[int] | None = None
                  ) -> dict[str, float]:
    """Max deviation (fraction of the lid speed) of each centreline profile from the reference (of frame ``i``
    or averaged over the frames ``averaged_over``)."""
    return {profile: float(dev.max())
            for profile, dev in cavity_deviations(result, spec, i, reference, skip, averaged_over).items()}


def run_measured(spec: CaseSpec, out_dir: Path, progress=None) -> tuple[Result, float]:
    start = time.perf_counter()
    result = run(spec, out_dir, progress=progress)
    return result, time.perf_counter() - start


def channel_spec(case: str, re: float, method: str, resolution: int, t_end: float = 0.5,
                 viscous_blend: float = 0.0, stabilisers: Stabilisers | None = None) -> CaseSpec:
    """The Poiseuille/Couette spec :func:`channel_case` runs (no VTU frames; optionally with stabilisers)."""
    spec = preset(case, re=re, method=method, resolution=resolution, t_end=t_end, viscous_blend=viscous_blend)
    update = {"output": spec.output.model_copy(update={"vtu": False})}
    if stabilisers is not None:
        update["stabilisers"] = stabilisers
    return spec.model_copy(update=update)


def channel_case(case: str, re: float, method: str, resolution: int, out_dir: Path, t_end: float = 0.5,
                 progress=None, viscous_blend: float = 0.0, stabilisers: Stabilisers | None = None):
    """Run a Poiseuille/Couette case and measure it at 0.01, 0.1 and 0.5 s (``progress``: the
    solver's callback, see :func:`fpm_core.run`)."""
    spec = channel_spec(case, re, method, resolution, t_end, viscous_blend, stabilisers)
    result, wall = run_measured(spec, out_dir, progress)
    times = [t for t in CHANNEL_TIMES if t <= t_end + 1e-12]
    n_steps = int(result.metadata["n_steps"])
    rows = [ProfileError(f"{case} Re {re:g}", method, resolution, t, e_max, e_rms, wall,
                         int(result.metadata["particles"]), n_steps)
            for t, e_max, e_rms in channel_errors(result, spec, times)]
    return spec, result, rows


def cavity_spec(method: str, resolution: int, re: float = 1.0, t_end: float | None = None,
                viscous_blend: float | None = None, upwinding: float | None = None,
                frame: str = "eulerian") -> CaseSpec:
    """The cavity spec :func:`cavity_case` runs (no VTU frames, with the volume field)."""
    params = {"re": re, "method": method, "resolution": resolution, "viscous_blend": viscous_blend,
              "upwinding": upwinding, "frame": frame}
    if t_end is not None:
        params["t_end"] = t_end
    spec = preset("cavity", **params)
    return spec.model_copy(update={"output": spec.output.model_copy(
        update={"vtu": False, "fields": ["density", "pressure", "kind", "volume"]})})


FD_REFERENCE_RE = (1.0, 100.0)
"""Reynolds numbers of cavity_fd_reference.csv; others are compared with Ghia et al. (1982)."""


def cavity_case(method: str, resolution: int, out_dir: Path, re: float = 1.0, t_end: float | None = None,
                progress=None, viscous_blend: float | None = None, upwinding: float | None = None,
                frame: str = "eulerian"):
    """Run the cavity preset and measure its final frame against the FD reference (Re 1, 100) or
    Ghia et al. (Re 400, 1000): ``row`` has the max and the RMS deviation over the points of both
    centreline profiles, ``errors`` the max of each profile."""
    spec = cavity_spec(method, resolution, re, t_end, viscous_blend, upwinding, frame)
    result, wall = run_measured(spec, out_dir, progress)
    deviations = cavity_deviations(result, spec,
                                   reference=cavity_reference if re in FD_REFERENCE_RE else ghia_reference)
    errors = {profile: float(dev.max()) for profile, dev in deviations.items()}
    rms = float(np.sqrt(np.mean(np.concatenate(list(deviations.values())) ** 2)))
    row = ProfileError(f"cavity Re {re:g}", method, resolution, float(result.times[-1]), max(errors.values()),
                       rms, wall, int(result.metadata["particles"]), int(result.metadata["n_steps"]))
    return spec, result, row, errors


@dataclass(frozen=True)
class TaylorGreenError:
    t: float
    decay_error: float  # max|v| / max|v_exact| − 1 over the particles
    l1_error: float  # mean |v − v_exact| / max|v_exact|
    wall_s: float
    particles: int
    steps: int


def _taylor_green_fields(result: Result, spec: CaseSpec, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Our velocity and the exact one at the particles of frame i (U = L = 1 in the preset, so Re = 1/ν)."""
    frame = result.frame(i)
    return frame["velocity"], taylor_green_velocity(frame["position"], float(result.times[i]), 1.0 / spec.fluid.nu)


def taylor_green_pointwise_errors(result: Result, spec: CaseSpec, i: int = -1) -> np.ndarray:
    """|v − v_exact| / max|v_exact| at each particle of frame i."""
    ours, exact = _taylor_green_fields(result, spec, i)
    return np.linalg.norm(ours - exact, axis=1) / np.linalg.norm(exact, axis=1).max()


def taylor_green_errors(result: Result, spec: CaseSpec, i: int = -1) -> tuple[float, float]:
    """(decay error, L1 error) of frame i against the exact vortex at the particles' positions.

    Decay error: max|v| over the particles against max|v_exact| over the same positions
    (the lattice need not hold the field's maximum point); L1: mean |v − v_exact| / max|v_exact|.
    """
    ours, exact = _taylor_green_fields(result, spec, i)
    decay = np.linalg.norm(ours, axis=1).max() / np.linalg.norm(exact, axis=1).max() - 1.0
    return float(decay), float(taylor_green_pointwise_errors(result, spec, i).mean())


def taylor_green_spec(method: str = "fpm", resolution: int = 50, re: float = 100.0, t_end: float = 2.0,
                      viscous_blend: float | None = None) -> CaseSpec:
    """The taylor_green preset, optionally with another viscous blend (the study's "fpm" is the nested term)."""
    spec = preset("taylor_green", method=method, resolution=resolution, re=re, t_end=t_end)
    if viscous_blend is None:
        return spec
    return spec.model_copy(update={"discretisation": spec.discretisation.model_copy(
        update={"viscous_blend": viscous_blend})})


def taylor_green_case(out_dir: Path, progress=None, **params) -> tuple[CaseSpec, Result, TaylorGreenError]:
    """Run :func:`taylor_green_spec` (``params``: method, resolution, re, t_end, viscous_blend); measure the last frame."""
    spec = taylor_green_spec(**params)
    result, wall = run_measured(spec, out_dir, progress)
    decay, l1 = taylor_green_errors(result, spec)
    return spec, result, TaylorGreenError(float(result.times[-1]), decay, l1, wall, int(result.metadata["particles"]),
                                          int(result.metadata["n_steps"]))


def elliptical_drop_errors(result: Result, i: int = -1) -> dict[str, float]:
    """Semi-axes of frame i against the ODE (references.elliptical_drop_axes), as relative errors.

    Ours: the extreme particles' coordinates scaled by their initial ones, R max y(t)/max y(0)
    (semi-major, along y) and R max x(t)/max x(0) (semi-minor): in the analytic flow
    every particle moves as (x0 a/R, y0 b/R), so this follows one material point on each axis.
    """
    t = float(result.times[i])
    ref = elliptical_drop_axes(t) if t > 0.0 else None
    start, now = result.frame(0)["position"], result.frame(i)["position"]
    stretch = now.max(axis=0) / start.max(axis=0)
    a, b = (ref.a[-1], ref.b[-1]) if ref is not None else (1.0, 1.0)
    return {"t": t, "semi_major": float(stretch[1] / b - 1.0), "semi_minor": float(stretch[0] / a - 1.0),
            "b_ode": float(b), "a_ode": float(a)}


def elliptical_drop_case(out_dir: Path, progress=None, **params) -> tuple[CaseSpec, Result, dict[str, float]]:
    """Run the elliptical_drop preset (``params``: method, resolution, t_end) and measure its last frame."""
    spec = preset("elliptical_drop", **params)
    result, wall = run_measured(spec, out_dir, progress)
    return spec, result, {**elliptical_drop_errors(result), "wall_s": wall,
                          "particles": int(result.metadata["particles"]), "steps": int(result.metadata["n_steps"])}


DAM_BREAK_FIG9_TIMES = (1.45, 2.0)
FRONT_REFERENCES = ("MM1952_n2eq2_a1.125in", "MM1952_n2eq2_a2.25in", "KO1996_via_pysph", "KO1996_via_dualsphysics")
"""Front histories compared with ours: Martin & Moyce (1952) and Koshizuka & Oka (1996) experiments."""


def dam_break_case(method: str, out_dir: Path, t_star_end: float = 3.3, progress=None, **params):
    """Run the dam-break preset to t* = t_star_end (t* = t √(g/H0)), without VTU frames;
    returns (spec, result, error or None).

    A run that stops (RunError) still returns its result: every frame up to the failure is kept.
    """
    base = preset("dam_break", method=method, **params)
    scale = base.output.measures[-1].scale  # √(H0/g)
    spec = base.model_copy(update={"time": base.time.model_copy(update={"t_end": t_star_end * scale}),
                                   "output": base.output.model_copy(update={"vtu": False})})
    try:
        result, _ = run_measured(spec, out_dir, progress)
        error = None
    except RunError as err:
        result, error = Result.open(out_dir), err
    return spec, result, error


def dam_break_table(result: Result, times=None) -> dict[str, np.ndarray]:
    """SR and HT (over H0) at the Table 1 times t*, interpolated between frames; NaN after a stop."""
    times = dam_break_table1().times if times is None else np.asarray(times)
    d = result.diagnostics
    t_star = d["t_star"]
    inside = times <= t_star[-1] + 1e-9
    out = {"t_star": times}
    for key, name in (("SR", "surge_front"), ("HT", "water_height")):
        out[key] = np.where(inside, np.interp(times, t_star, d[name]), np.nan)
    return out


def dam_break_front_history(result: Result, max_front: float = 4.5) -> dict[str, float]:
    """RMS difference of our front Z = SR from each reference series, in Martin & Moyce's variables.

    Only reference points with Z ≤ ``max_front`` count: the preset's tank ends at 5 H0.

    Martin & Moyce and Koshizuka & Oka plot Z = x/a against T = t √(2g/a), a the column width;
    our column is square (a = H0), so Z = SR and T = √2 t*. Their columns are twice as high as
    wide (n² = 2): the comparison is of shape, not a like-for-like validation.
    """
    series = dam_break_reference()
    d = result.diagnostics
    t_mm = np.sqrt(2.0) * d["t_star"]
    out = {}
    for name in FRONT_REFERENCES:
        ref = series[name, "front"]
        use = (ref.t_norm > 0.0) & (ref.t_norm <= t_mm[-1]) & (ref.value <= max_front)
        ours = np.interp(ref.t_norm[use], t_mm, d["surge_front"])
        out[name] = float(np.sqrt(np.mean((ours - ref.value[use]) ** 2)))
    return out


@dataclass(frozen=True)
class StillWater:
    """A tank at rest after t* = t √(g/H): every quantity over its scale (H, ρ0 g H, √(gH))."""

    t_star: float
    level_drift: float  # (mean surface height now − at the start) / H
    floor_pressure: float  # mean bottom-row p + ρ0 g y, over ρ0 g H
    weight_pressure: float  # the same over the water's weight per width, g Σ m / width (ρ0 g H compressed)
    max_speed: float  # fastest fluid particle in the last frame / √(gH)
    packing: float  # largest |interior number density / start − 1| over the run


def _surface_level(frame, dx: float) -> float:
    """Mean over the columns of particles (bins of dx along x) of the top particle's y + dx/2."""
    x = frame["position"][frame["kind"] == 0]
    column = np.floor(x[:, 0] / dx).astype(int)
    tops = np.full(column.max() - column.min() + 1, -np.inf)
    np.maximum.at(tops, column - column.min(), x[:, 1])
    return float(tops[np.isfinite(tops)].mean() + 0.5 * dx)


def still_water_measures(result: Result, spec: CaseSpec) -> StillWater:
    """Level, floor pressure, speed and packing of a still_water run (its last frame against its first)."""
    block = spec.geometry.fluid[0]
    depth, width, dx = block.size[1], block.size[0], block.spacing
    g, rho0 = float(np.hypot(*spec.body_force)), spec.fluid.rho0
    first, last = result.frame(0), result.frame(-1)
    fluid = last["kind"] == 0
    x, p = last["position"][fluid], last["pressure"][fluid]
    bottom = x[:, 1] < dx
    floor = float(np.mean(p[bottom] + rho0 * g * x[bottom, 1]))
    mass = float(np.sum(first["density"][fluid] * first["volume"][fluid]))
    d = result.diagnostics
    return StillWater(
        t_star=float(d["t_star"][-1]),
        level_drift=(_surface_level(last, dx) - _surface_level(first, dx)) / depth,
        floor_pressure=floor / (rho0 * g * depth),
        weight_pressure=floor / (g * mass / width),
        max_speed=float(d["max_speed"][-1] / np.sqrt(g * depth)),
        packing=float(np.nanmax(np.abs(d["packing"] - 1.0))),
    )


def still_water_case(method: str, out_dir: Path, t_star_end: float, free_surface: FreeSurface | None = None,
                     stabilisers: Stabilisers | None = None, continuity: str = "method",
                     **params) -> tuple[CaseSpec, StillWater]:
    """Run the still_water preset to t* = t_star_end with the volume field written (for the water's mass);
    ``free_surface`` or ``stabilisers`` in place of the preset's, to measure another surface condition or
    stabiliser, ``continuity`` as the discretisation's."""
    base = preset("still_water", method=method, **params)
    scale = base.output.measures[-1].scale
    spec = base.model_copy(update={
        "free_surface": free_surface or base.free_surface,
        "stabilisers": stabilisers or base.stabilisers,
        "time": base.time.model_copy(update={"t_end": t_star_end * scale}),
        "output": base.output.model_copy(update={"fields": [*base.output.fields, "volume"]})})
    spec = with_continuity(spec, continuity)
    result, _ = run_measured(spec, out_dir)
    return spec, still_water_measures(result, spec)


COLUMN_REFERENCES = {"MM1952_n2eq2_a2.25in": 9.2, "MM1952_n2eq2_a1.125in": None, "KO1996_via_pysph": None,
                     "KO1996_via_dualsphysics": None}
"""2:1 column front references and the T up to which each is compared (None: all of it)."""


def sliding_layer(method: str, continuity: str = "method", t_end: float = 2.0) -> CaseSpec:
    """A thin layer clumping test (issue 11): four rows of 40 particles (dx = 0.5 m) sliding along a periodic bed
    of three wall rows at 20 m/s with a velocity wave of ±2 m/s over its 20 m, the dam break's physics at its
    scale (``presets.free_surface_case``, H0 = 25 m, c0 = 10 √(g H0)); ``continuity`` as the discretisation's."""
    dx, across, rows = 0.5, 40, 4
    length = across * dx
    bed = [WallSegment(start=(0.0, -(r + 0.5) * dx), end=(length, -(r + 0.5) * dx), count=across) for r in range(3)]
    layer = FluidBlock(origin=(0.0, 0.0), size=(length, rows * dx), counts=(across, rows), hydrostatic=True,
                       velocity=(f"20 + 2*sin(2*pi*x/{length})", "0"))
    spec = free_surface_case("sliding_layer", method=method, fluid=[layer], walls=bed, dx=dx, depth=25.0,
                              h_over_dx=H_OVER_DX_FREE_SURFACE, courant=COURANT_FREE_SURFACE, sound_speed_factor=10.0,
                              t_end=t_end, measures=[], output_interval=1.0)
    tree = spec.model_dump(mode="json")
    tree["geometry"]["periodic"] = [[0.0, length], None]
    return with_continuity(CaseSpec.model_validate(tree), continuity)


def with_continuity(spec: CaseSpec, continuity: str) -> CaseSpec:
    """``spec`` with ``discretisation.continuity`` set, validated (a form that does not apply is refused); the
    spec itself for its own form."""
    if continuity == spec.discretisation.continuity:
        return spec
    tree = spec.model_dump(mode="json")
    tree["discretisation"]["continuity"] = continuity
    return CaseSpec.model_validate(tree)


def largest_number_density(solver) -> float:
    """The largest Σ_j W_ij ΔV_j⁰ (physics.number_density, self and walls included) over a FlowSolver's fluid
    particles at their current positions: 1 on a start lattice, above where particles clump."""
    nf = solver.nf
    solver._neighbours(solver.x)
    n = np.empty(nf)
    number_density(solver.x, solver.box.length, solver.start, solver.index, solver.scene.volume, solver.h,
                   solver.kernel, np.zeros(nf, dtype=bool), nf, n)
    return float(n.max())


def column_case(method: str, out_dir: Path, resolution: int = 50, t_mm_end: float = 10.0, continuity: str = "method",
                **params):
    """The dam_break preset as a 2:1 column (width a = 12.5 m, height 2a, tank 16 a, ``resolution``
    across a) to T = t √(2g/a) = t_mm_end, with ``discretisation.continuity``; returns (spec, result, error or
    None)."""
    a = 12.5
    spec = preset("dam_break", method=method, resolution=resolution, width=a, height=2.0 * a, tank_length=16.0 * a,
                  t_end=t_mm_end / np.sqrt(2.0 * 9.81 / a), **params)
    spec = with_continuity(spec, continuity)
    try:
        result, _ = run_measured(spec, out_dir)
        error = None
    except RunError as err:
        result, error = Result.open(out_dir), err
    return spec, result, error


def column_front_rms(result: Result, spec: CaseSpec) -> dict[str, float]:
    """RMS of Z = x_front/a (the preset's surge_front) against each COLUMN_REFERENCES series, in Martin &
    Moyce's T = t √(2g/a), over the reference points up to its T limit and the end of the run."""
    a = spec.output.measures[0].scale
    g = float(np.hypot(*spec.body_force))
    d = result.diagnostics
    t_mm = result.times * np.sqrt(2.0 * g / a)
    series = dam_break_reference()
    out = {}
    for name, limit in COLUMN_REFERENCES.items():
        ref = series[name, "front"]
        use = (ref.t_norm > 0.0) & (ref.t_norm <= min(limit or np.inf, t_mm[-1]))
        out[name] = float(np.sqrt(np.mean((np.interp(ref.t_norm[use], t_mm, d["surge_front"]) - ref.value[use]) ** 2)))
    return out


def square_column_history_rms(result: Result, t_star_end: float = 3.3) -> dict[str, float]:
    """RMS over t* ≤ t_star_end of the square column's front and height (over H0) against the
    ``front_unattributed_jaxsph`` and ``height_unattributed_jaxsph`` series (the ones that match Table 1)."""
    d = result.diagnostics
    series = dam_break_reference()
    out = {}
    for key, (name, quantity) in (("surge_front", ("front_unattributed_jaxsph", "front")),
                                  ("water_height", ("height_unattributed_jaxsph", "height"))):
        ref = series[name, quantity]
        use = ref.t_norm <= min(t_star_end, d["t_star"][-1])
        out[key] = float(np.sqrt(np.mean((np.interp(ref.t_norm[use], d["t_star"], d[key]) - ref.value[use]) ** 2)))
    return out


def write_fig9(results: dict[str, Result], path: Path, times=DAM_BREAK_FIG9_TIMES) -> Path:
    """Fig. 9: particles coloured by pressure at t* = 1.45 and 2.0, one column per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(times), len(results), figsize=(6.0 * len(results), 1.2 + 1.7 * len(times)),
                             squeeze=False, layout="constrained")
    for col, (method, result) in enumerate(results.items()):
        t_star = result.diagnostics["t_star"]
        for row, t in enumerate(times):
            ax = axes[row, col]
            i = int(np.argmin(np.abs(t_star - t)))
            frame = result.frame(i)
            fluid = frame["kind"] == 0
            x = frame["position"]
            ax.scatter(x[~fluid, 0], x[~fluid, 1], s=0.5, c="0.6")
            sc = ax.scatter(x[fluid, 0], x[fluid, 1], s=2, c=frame["pressure"][fluid] / 1e3, cmap="jet",
                            vmin=0.0, vmax=250.0)
            late = "" if abs(t_star[i] - t) < 0.05 else " (run stopped earlier)"
            ax.set_title(f"{method.upper()}  t* = {t_star[i]:.2f}{late}", fontsize=9)
            ax.set_aspect("equal")
            ax.set_xlim(-2, 127)
            ax.set_ylim(-2, 30)
    fig.colorbar(sc, ax=axes, label="p (kPa)", shrink=0.9)
    fig.suptitle("Fig. 9: dam collapse, particles coloured by pressure (grey: wall particles)", fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _dam_break_section(out_dir: Path, methods, runs: "_Runs") -> list[str]:
    """Table 1 (ours beside the experiment and the paper) and Fig. 9, from runs to t* = 3.3."""
    table = dam_break_table1()
    results, measured = {}, {}
    for method in methods:
        _, results[method], error = dam_break_case(method, out_dir / "runs" / f"dam_break_{method}",
                                                   progress=runs(f"dam break {method.upper()}"))
        measured[method] = dam_break_table(results[method])
        if error is not None:
            measured[method]["note"] = f"stopped: {error}"
    write_fig9(results, out_dir / "fig9_dam_break.png")
    head = " | ".join(f"SR {m.upper()} | HT {m.upper()}" for m in methods)
    lines = ["## Dam collapse, Table 1 (SR, HT over H0)", "",
             f"| t* | SR exp | HT exp | {head} | SR paper FPM | HT paper FPM | SR Monaghan | HT Monaghan |",
             "|---|---|---|" + "---|---|" * len(methods) + "---|---|---|---|"]
    for k, t in enumerate(table.times):
        ours = " | ".join(f"{measured[m]['SR'][k]:.3f} | {measured[m]['HT'][k]:.3f}" for m in methods)
        lines.append(f"| {t:.2f} | {table.SR_exp[k]:.2f} | {table.HT_exp[k]:.2f} | {ours} | {table.SR_p[k]:.2f} | "
                     f"{table.HT_p[k]:.2f} | {table.SR_m[k]:.2f} | {table.HT_m[k]:.2f} |")
    return lines + [f"- {m.upper()}: {measured[m]['note']}" for m in methods if "note" in measured[m]]


CHANNEL_FIGURES = (("poiseuille", 0.025), ("poiseuille", 0.1), ("couette", 0.025), ("couette", 0.1))
"""The (case, Re) of Figs. 3-6."""


class _Runs:
    """Numbers the report's runs and asks ``progress(index, total, label)`` for each run's solver callback."""

    def __init__(self, total: int, progress):
        self.total, self.progress, self.index = total, progress, 0

    def __call__(self, label: str):
        self.index += 1
        return None if self.progress is None else self.progress(self.index, self.total, label)


def _benchmark_section(out_dir: Path, methods, runs: "_Runs") -> list[str]:
    """Taylor–Green (Re 100, 50×50, t = 2) and the elliptical drop (dx = 0.025 m, t = 0.0076 s)."""
    lines = ["## Taylor–Green vortex (Re 100, 50×50, Lagrangian, t = 2) and elliptical drop (dx = 0.025 m, "
             "t = 0.0076 s)", "",
             "Taylor–Green: decay = max|v| / max|v_exact| − 1, L1 = mean |v − v_exact| / max|v_exact| "
             "(exact solution). Drop: semi-axes against the ODE of Monaghan (1994), integrated by RK4.", "",
             "| case | method | error 1 | error 2 | wall s |", "|---|---|---|---|---|"]
    def row(case: str, method: str, run, cells) -> str:
        """The table row of one run: its two errors and wall time, or where it stopped."""
        try:
            _, _, measured = run(out_dir / "runs" / f"{case}_{method}", method=method,
                                 progress=runs(f"{case} {method.upper()}"))
            return f"| {case} | {method} | {cells(measured)} |"
        except RunError as err:
            return f"| {case} | {method} | stopped: {err} | | |"

    for method in methods:
        lines.append(row("taylor_green", method, taylor_green_case,
                         lambda tg: f"decay {100 * tg.decay_error:+.3f} % | L1 {100 * tg.l1_error:.3f} % | "
                                    f"{tg.wall_s:.1f}"))
        lines.append(row("elliptical_drop", method, elliptical_drop_case,
                         lambda d: f"semi-major {100 * d['semi_major']:+.3f} % | semi-minor "
                                   f"{100 * d['semi_minor']:+.3f} % | {d['wall_s']:.1f}"))
    return lines


CAVITY_HIGH_RE = ((400.0, 64, 30.0), (1000.0, 100, 40.0))
"""(Re, particles across, lid times L/U) of the report's cavity runs against Ghia (issue 12's targets)."""


def _cavity_high_re_section(out_dir: Path, runs: "_Runs") -> list[str]:
    """The cavity at Re 400 (64²) and 1000 (100²) with the preset's defaults, against Ghia et al. (1982)."""
    lines = ["## Cavity at Re 400 and 1000 against Ghia et al. (1982) (`ghia1982_cavity.csv`)", "",
             "Max centreline deviation, % of the lid speed, with the preset's defaults; at Re 400 also without "
             "Ghia's point v(0.9063) = −0.238, which does not lie smoothly between its neighbours.", "",
             "| Re | particles across | L/U | u | v | v without the odd point | wall s |", "|---|---|---|---|---|---|---|"]
    for re, resolution, lid_times in CAVITY_HIGH_RE:
        side, lid, _ = _cavity(cavity_spec("fpm", resolution, re))
        label = f"cavity Re {re:g} FPM {resolution}"
        try:
            spec, result, row, errors = cavity_case("fpm", resolution, out_dir / "runs" / f"cavity_re{re:g}",
                                                    re=re, t_end=lid_times * side / lid, progress=runs(label))
        except RunError as err:
            lines.append(f"| {re:g} | {resolution} | {lid_times:g} | stopped: {err} | | | |")
            continue
        skip = (GHIA_ODD_POINTS[re],) if re in GHIA_ODD_POINTS else ()
        without = cavity_errors(result, spec, reference=ghia_reference, skip=skip)["v_horizontal_centreline"]
        lines.append(f"| {re:g} | {resolution} | {lid_times:g} | {100 * errors['u_vertical_centreline']:.2f} | "
                     f"{100 * errors['v_horizontal_centreline']:.2f} | {100 * without:.2f} | {row.wall_s:.0f} |")
    return lines


LAGRANGIAN_CAVITY = (32, 8.0, 0.04)
"""(particles across, lid times L/U, L/U between frames) of the report's Lagrangian cavity at Re 100: the
screening size of docs/validation.md, about 2 CPU-minutes (64² to 10 L/U takes 10–20)."""


def lagrangian_cavity_spec(resolution: int, lid_times: float, every: float, method: str = "fpm") -> CaseSpec:
    """``cavity(re=100, frame="lagrangian")`` to ``lid_times`` L/U with a frame every ``every`` L/U (no VTU)."""
    probe = cavity_spec(method, resolution, re=100.0, frame="lagrangian")
    side, lid, _ = _cavity(probe)
    spec = cavity_spec(method, resolution, re=100.0, t_end=lid_times * side / lid, frame="lagrangian")
    return spec.model_copy(update={"output": spec.output.model_copy(
        update={"every": max(1, round(every * side / lid / spec.time.dt))})})


def _lagrangian_cavity_section(out_dir: Path, runs: "_Runs") -> list[str]:
    """The Lagrangian cavity at Re 100 (LAGRANGIAN_CAVITY) against cavity_fd_reference.csv, with its steadiness."""
    resolution, lid_times, every = LAGRANGIAN_CAVITY
    lines = [f"## Lagrangian cavity, Re 100, {resolution}² (`cavity(re=100, frame=\"lagrangian\")`, "
             "`cavity_fd_reference.csv`)", "",
             f"Max centreline deviation, % of the lid speed, over the last 2 L/U (frames every {every:g} L/U; "
             f"probe h = {PROBE_H_OVER_DX:g} dx): the last frame, the profiles averaged over the 2 L/U, the largest "
             f"change of the profiles over one L/U (steady: ≤ {100 * STEADY_CHANGE:g} %) and the swing of the "
             "frames' max deviation. docs/validation.md, \"Lagrangian cavity\", has 64² and the variants.", "",
             "| L/U | last frame u / v | averaged u / v | change per L/U | swing | steady | wall s |",
             "|---|---|---|---|---|---|---|"]
    spec = lagrangian_cavity_spec(resolution, lid_times, every)
    try:
        result, wall = run_measured(spec, out_dir / "runs" / "cavity_lagrangian_re100",
                                    runs(f"cavity Re 100 Lagrangian FPM {resolution}"))
    except RunError as err:
        return lines + [f"| {lid_times:g} | stopped: {err} | | | | | |"]
    s = cavity_steadiness(result, spec)
    lines.append(f"| {lid_times:g} | {100 * s['u']:.2f} / {100 * s['v']:.2f} | {100 * s['u_averaged']:.2f} / "
                 f"{100 * s['v_averaged']:.2f} | {100 * s['change']:.2f} | {100 * s['swing']:.2f} | "
                 f"{'yes' if s['change'] <= STEADY_CHANGE else 'no'} | {wall:.0f} |")
    return lines


def write_report(out_dir: Path, resolutions=(10, 20, 40, 80), methods=("fpm", "sph"), progress=None,
                 high_re: bool = False) -> Path:
    """Run the validation cases and write ``summary.md`` with PNG plots in the style of Figs. 3–7 and 9, and Table 1
    (each run's files under ``runs/``); with ``high_re`` also the cavity at Re 400 and 1000 (CAVITY_HIGH_RE,
    about 10 CPU-minutes more).

    ``progress(index, total, label)``, called as each run starts ("[3/21] couette Re 0.025 FPM"), returns
    that run's solver progress callback (see :func:`fpm_core.run`) or None.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cavity_methods = methods + ("cspm",)
    runs = _Runs(len(methods) * (len(CHANNEL_FIGURES) + len(resolutions) + 3) + len(cavity_methods) + 1
                 + (len(CAVITY_HIGH_RE) if high_re else 0), progress)
    rows: list[ProfileError] = []
    lines = ["# fpmflow validation report", "",
             "Errors: max over fluid particles, as % of the peak velocity (Poiseuille), plate speed (Couette) "
             "or lid speed (cavity); references: Morris et al. (1997) series at the same time, "
             "`cavity_fd_reference.csv` (grid-converged FD).", ""]
    for fig, (case, re) in enumerate(CHANNEL_FIGURES, start=3):
        fig_ax = plt.subplots(figsize=(6, 4.5))
        ax = fig_ax[1]
        for method, marker in zip(methods, "os^"):
            spec, result, case_rows = channel_case(case, re, method, 40, out_dir / "runs" / f"{case}_re{re:g}_{method}",
                                                   progress=runs(f"{case} Re {re:g} {method.upper()}"))
            rows += case_rows
            for t in CHANNEL_TIMES:
                frame = result.frame(frame_at(result, t))
                fluid = frame["kind"] == 0
                y, u = frame["position"][fluid, 1], frame["velocity"][fluid, 0]
                ax.plot(u * 1e3, y * 1e3, marker, ms=3, mfc="none", label=f"{method.upper()} t = {t:g} s")
        yy = np.linspace(0, 1e-3, 201)
        for t in CHANNEL_TIMES:
            ref, _ = channel_reference(spec, yy, t)
            ax.plot(ref * 1e3, yy * 1e3, "k-", lw=1)
        ax.set_xlabel("u (mm/s)")
        ax.set_ylabel("y (mm)")
        ax.set_title(f"Fig. {fig}: {case} Re {re:g} (lines: series)")
        ax.legend(fontsize=7)
        fig_ax[0].tight_layout()
        fig_ax[0].savefig(out_dir / f"fig{fig}_{case}_re{re:g}.png", dpi=100)
        plt.close(fig_ax[0])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    failures = []
    for method, marker in zip(cavity_methods, "os^"):
        try:
            spec, result, row, errors = cavity_case(method, 40, out_dir / "runs" / f"cavity_{method}",
                                                    progress=runs(f"cavity Re 1 {method.upper()}"))
        except RunError as err:
            failures.append(f"- cavity Re 1, {method.upper()}: the run stopped — {err}")
            continue
        rows.append(row)
        for ax, (profile, (coord, value)) in zip(axes, cavity_profiles(result, spec).items()):
            ax.plot(coord, value, marker, ms=3, mfc="none", label=method.upper())
    for ax, profile in zip(axes, CAVITY_PROFILES):
        c, v = cavity_reference(1.0, profile)
        ax.plot(c, v, "k-", lw=1, label="FD reference")
        ax.set_title(f"Fig. 7: {profile.replace('_', ' ')}")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "fig7_cavity.png", dpi=100)
    plt.close(fig)
    convergence = {}
    for method in methods:
        errs = []
        for n in resolutions:
            _, _, case_rows = channel_case("poiseuille", 0.1, method, n, out_dir / "runs" / f"conv_{method}_{n}",
                                           progress=runs(f"convergence poiseuille Re 0.1 {method.upper()} {n}"))
            errs.append(case_rows[-1].max_error)
            rows.append(case_rows[-1])
        convergence[method] = errs
    lines += ["| case | method | particles across | t (s) | max error % | RMS % | wall s |",
              "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.case} | {r.method} | {r.resolution} | {r.t:g} | {100 * r.max_error:.3f} | "
                     f"{100 * r.rms_error:.3f} | {r.wall_s:.1f} |")
    if failures:
        lines += ["", "Runs that stopped:", "", *failures]
    lines += ["", "## Convergence (Poiseuille Re 0.1, t = 0.5 s)", "",
              "| method | " + " | ".join(map(str, resolutions)) + " | observed order |",
              "|---|" + "---|" * (len(resolutions) + 1)]
    for method, errs in convergence.items():
        order = np.polyfit(np.log(1.0 / np.array(resolutions)), np.log(errs), 1)[0]
        lines.append(f"| {method} | " + " | ".join(f"{100 * e:.3f} %" for e in errs) + f" | {order:.2f} |")
    lines += ["", *_lagrangian_cavity_section(out_dir, runs)]
    lines += ["", *_benchmark_section(out_dir, methods, runs)]
    lines += ["", *_dam_break_section(out_dir, methods, runs)]
    if high_re:
        lines += ["", *_cavity_high_re_section(out_dir, runs)]
    lines += ["", *(f"![{p.stem}]({p.name})" for p in sorted(out_dir.glob("fig*.png")))]
    (out_dir / "summary.md").write_text("\n".join(lines) + "\n")
    (out_dir / "errors.json").write_text(json.dumps([asdict(r) for r in rows], indent=1))
    return out_dir / "summary.md"
