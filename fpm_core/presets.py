"""The paper's cases (Section 5) as small functions returning specs with its parameters.

Every preset takes ``method``, ``resolution`` (fluid particles across the channel width, the
cavity side, the dam-break column's width or the still water's depth; the paper's value by
default) and ``t_end``.
"""

from __future__ import annotations

import inspect
import math
from typing import Annotated, Callable, Literal

from pydantic import ConfigDict, Field, validate_call

from .kernels import SUPPORT
from .physics import sound_speed_estimate
from .references import elliptical_drop_pressure
from .spec import (
    ArtificialViscosity,
    CaseSpec,
    DeltaSPH,
    Discretisation,
    Fluid,
    FreeSurface,
    FluidBlock,
    FluidDisc,
    Geometry,
    LinearEOS,
    NormalisedTime,
    OutputSpec,
    ParticleShifting,
    RepulsiveForce,
    SoundSpeedEstimate,
    Stabilisers,
    SurgeFront,
    TaitEOS,
    TimeSpec,
    TransportVelocity,
    WallSegment,
    WaterHeight,
)
from .timestep import AUTO

WATER = Fluid(rho0=1000.0, nu=1e-6)
CHANNEL_WIDTH = 1e-3  # l, m (Sections 5.1-5.3)
PAPER_RESOLUTION = 40
H_OVER_DX = 1.1  # h / dx throughout Section 5
PAPER_DT = 1e-4  # s, at 40 particles across (Sections 5.1-5.2)
MIN_CHANNEL_RESOLUTION = 10
"""The channels are periodic over l/2 = resolution/2 spacings: from 10 across it exceeds 2 × 2h = 4.4 dx."""


# Preset parameters, bounded so that a preset is cheap to build from any accepted value
# (the size of the case it builds is checked afterwards, by case_size and the caller's limits).
Method = Literal["fpm", "cspm", "sph"]
Reynolds = Annotated[float, Field(gt=0.0, le=1e4, description="Reynolds number")]
Resolution = Annotated[int, Field(ge=4, le=4000, description="particles across the channel, cavity or column")]
EndTime = Annotated[float, Field(gt=0.0, le=1e6, description="simulated time, s")]
Blend = Annotated[float, Field(ge=0.0, le=1.0, description="0: nested viscous term (Eq. 21), 1: direct Laplacian")]
Upwinding = Annotated[float, Field(ge=0.0, le=2.0, description="weight of the upwind dissipation (Eulerian frame)")]
Length = Annotated[float, Field(ge=1e-3, le=1e4, description="m")]
SoundSpeedFactor = Annotated[float, Field(ge=1.0, le=1e3, description="c0 / sqrt(g H0)")]
SmoothingRatio = Annotated[float, Field(ge=1.0, le=3.0, description="h / dx")]
Courant = Annotated[float, Field(gt=0.0, le=0.5, description="dt c0 / h")]


def _scaled_dt(paper_dt: float, resolution: int) -> float:
    """The paper's dt, scaled with dx² (the viscous limit) away from its resolution."""
    return paper_dt * min(1.0, (PAPER_RESOLUTION / resolution) ** 2)


def _channel(name, *, method, resolution, t_end, viscous_blend, body_force, top_speed, peak_speed, output_every):
    """Plates at y = 0 and y = l, periodic along x over l/2 (Fig. 2), one wall row on each plate."""
    if resolution < MIN_CHANNEL_RESOLUTION or resolution % 2:
        raise ValueError(f"resolution must be an even number >= {MIN_CHANNEL_RESOLUTION} (particles across the "
                         f"channel; the periodic length, resolution/2 spacings, must exceed twice the kernel support)")
    dx = CHANNEL_WIDTH / resolution
    nx = resolution // 2
    length = nx * dx
    c = 10.0 * peak_speed  # M = 0.1, as in the paper
    dt = _scaled_dt(PAPER_DT, resolution)
    return CaseSpec(
        name=name,
        geometry=Geometry(
            fluid=[FluidBlock(origin=(0.0, 0.0), size=(length, CHANNEL_WIDTH), counts=(nx, resolution))],
            walls=[
                WallSegment(start=(0.0, 0.0), end=(length, 0.0), count=nx),
                WallSegment(start=(0.0, CHANNEL_WIDTH), end=(length, CHANNEL_WIDTH), count=nx,
                            velocity=(top_speed, 0.0)),
            ],
            periodic=((0.0, length), None),
        ),
        fluid=WATER,
        eos=LinearEOS(sound_speed=c),
        body_force=(body_force, 0.0),
        # r0 = dx/2, the initial fluid-wall gap: no force at rest, repulsion only on approach
        wall_force=RepulsiveForce(strength=(10.0 * peak_speed) ** 2, cutoff=0.5 * dx),
        discretisation=Discretisation(method=method, h_over_dx=H_OVER_DX, viscous_blend=viscous_blend),
        time=TimeSpec(t_end=t_end, dt=dt),
        output=OutputSpec(every=max(1, round(output_every / dt)), fields=["density", "pressure", "kind"]),
    )


def poiseuille(re: Reynolds = 0.025, method: Method = "fpm", resolution: Resolution = PAPER_RESOLUTION,
               t_end: EndTime = 0.5, viscous_blend: Blend = 0.0) -> CaseSpec:
    """Section 5.1: body-force-driven flow between fixed plates; F = 8νV0/l² with V0 = Re ν / l.

    ``viscous_blend`` (every viscous preset): 0 is the paper's nested viscous term (Eq. 21);
    1 the direct quadratic-fit Laplacian (see ``Discretisation.viscous_blend``).
    """
    peak = re * WATER.nu / CHANNEL_WIDTH
    force = 8.0 * WATER.nu * peak / CHANNEL_WIDTH**2
    return _channel(f"poiseuille_re{re:g}", method=method, resolution=resolution, t_end=t_end,
                    viscous_blend=viscous_blend, body_force=force, top_speed=0.0, peak_speed=peak, output_every=0.01)


def couette(re: Reynolds = 0.025, method: Method = "fpm", resolution: Resolution = PAPER_RESOLUTION,
            t_end: EndTime = 0.5, viscous_blend: Blend = 0.0) -> CaseSpec:
    """Section 5.2: the upper plate starts moving at V0 = Re ν / l at t = 0."""
    speed = re * WATER.nu / CHANNEL_WIDTH
    return _channel(f"couette_re{re:g}", method=method, resolution=resolution, t_end=t_end,
                    viscous_blend=viscous_blend, body_force=0.0, top_speed=speed, peak_speed=speed, output_every=0.01)


HIGH_RE_H_OVER_DX = 0.9
"""h/dx of the Eulerian cavity above Re 100 (Wendland C2): the eight nearest neighbours (docs/validation.md)."""


TRANSPORTED_H_OVER_DX = 1.3
"""h/dx of the Lagrangian cavity above Re 1 (Adami et al.'s scheme): at Re 100, 64², 10 L/U the profiles are
2.2 / 2.3 % of U off the FD reference against 8.5 / 5.2 % at h = 1.1 dx (docs/validation.md); dt stays
0.25 · 1.1 dx/c."""


def _cavity_lattice_walls(side: float, dx: float, h_over_dx: float, lid: float) -> list[WallSegment]:
    """Rows of wall particles on the fluid's lattice at dx/2, 3dx/2, … outside each wall line, as many as
    the kernel support needs (3 at h = 1.1 dx), with the 3 × 3 corner blocks; the rows above the lid
    line, corners included, move with the lid (as PySPH's cavity). Every row takes the extrapolated no-slip
    velocity 2 v_wall − the fluid's (Adami et al. 2012; with the continuity density, not the summation the
    preset uses, the moving particles clumped at the walls, docs/validation.md). The bottom row's middle
    piece comes first and a lid piece last (validation reads the side and lid speed there)."""
    rows = max(3, math.ceil(SUPPORT * h_over_dx))
    n, ext = round(side / dx), rows * dx
    slip = "no_slip_extrapolated"
    bottom, sides, top = [], [], []
    for r in range(rows):
        off = (r + 0.5) * dx
        bottom.append(WallSegment(start=(0.0, -off), end=(side, -off), count=n, slip=slip))
        for start, end in ((-ext, 0.0), (side, side + ext)):
            bottom.append(WallSegment(start=(start, -off), end=(end, -off), count=rows, slip=slip))
            top.append(WallSegment(start=(start, side + off), end=(end, side + off), count=rows, velocity=(lid, 0.0),
                                   slip=slip))
        for x in (-off, side + off):
            sides.append(WallSegment(start=(x, 0.0), end=(x, side), count=n, slip=slip))
        top.append(WallSegment(start=(0.0, side + off), end=(side, side + off), count=n, velocity=(lid, 0.0),
                               slip=slip))
    return bottom + sides + top


def cavity(re: Reynolds = 1.0, method: Method = "fpm", resolution: Resolution = PAPER_RESOLUTION,
           t_end: EndTime = 0.5, frame: Literal["eulerian", "lagrangian"] = "eulerian",
           viscous_blend: Blend | None = None, upwinding: Upwinding | None = None) -> CaseSpec:
    """Section 5.3: lid-driven square cavity, l = 1 mm; one row of 4n + 4 wall particles.

    The paper's wall rows (spacing dx/2, 316 particles at n = 40) are replaced by rows at
    spacing dx on the wall lines, each particle level with a fluid row or column, and one
    resting particle in each corner. Measured at n = 40 (Eulerian frame, t = 0.5 s): max
    centreline error 1.27 % of the lid speed against 3.41 % with the paper's layout; the
    half-spacing rows overweight the wall in every sum near it, and a lid particle in the
    corner drags the top of the side walls (corner at the lid speed: 3.48 %).

    The paper's sound speed "0.1 V_top" would be Mach 10. We take c from Eq. 28 with δ = 1 %
    and the length scale dx, not l: at the lid corners the velocity jumps across one particle
    spacing, and with c = 10 V_top (δ = 1 % on l) the corner particles compress by 50 % and the
    run stops (measured). At the paper's resolution this gives c = 0.063 m/s, M = 0.016.

    ``viscous_blend``: default 0 (the paper's nested viscous term) up to Re 1, 0.5 up to Re 100
    and 1 (the direct Laplacian alone) above: with the nested term alone the top fluid row at
    Re 100 develops a growing zig-zag (the operator cannot see it) and the run stops near
    t = 0.01 s (measured at 32² and 64²); at Re 400, 32², the blend 0.5 stops within 1.6 L/U
    and the blend 1 runs (measured to 6 L/U). Re 1000 at 32² still stops with it (1.3 L/U).

    ``upwinding`` (Eulerian frame; ``Discretisation.upwinding``): default 2 above Re 100 (in 1D
    the dissipation of the classical third-order upwind difference, |v| dx³/12 ∂⁴), else 0; above
    Re 100 also the walls' extrapolated ρ in ∇ρ, the Wendland C2 kernel and h = 0.9 dx (cubic
    spline, 1.1 dx below; dt stays 0.275 dx/c). Measured (docs/validation.md): at Re 1000, 32²,
    the central terms stop at 1.3 L/U at the downstream lid corner, upwinding 2 runs; at Re 400,
    64², 30 L/U the max deviation from Ghia falls from 2.93 % (u) / 3.73 % (v, without Ghia's
    odd point) to 2.83 / 2.45 % (cubic, h = 1.1 dx), 2.49 / 2.26 % (cubic, 1.0 dx) and
    1.46 / 1.59 % (Wendland C2, 0.9 dx); Re 1000, 100², 40 L/U: 2.01 / 2.39 %.

    ``frame="eulerian"`` (default) keeps the particles fixed and adds the convective terms:
    with moving particles the recirculation disorders them near the lid corners, and the
    nested viscous operator, blind to grid-scale modes, lets the noise grow until the run
    fails near t = 0.12 s (measured; see docs/validation.md). ``frame="lagrangian"`` is the
    paper's moving-particle version, with the wall force. Above Re 1 it is Adami et al.'s (2013)
    scheme: the particles move with the transport velocity (p_b = ρ0 c²), ρ is the summation density
    m_i Σ_j W_ij (no wall force, no δ-SPH), on three rows of lattice walls with the lid over the corners
    and the extrapolated no-slip velocity (``_cavity_lattice_walls``), the direct Laplacian, h = 1.3 dx,
    and with ``method="sph"`` the symmetric SPH pressure term; with FPM (and CSPM) a bulk viscosity
    ζ/ρ = c h (``Stabilisers.bulk_viscosity``): the fluctuation of the Lagrangian cavity is mostly its standing
    sound waves (at 32² the profiles move together at the lowest mode's frequency c/2l, ~4.75 per L/U), which
    the viscosity damps over ~10 L/U; (ζ/ρ)∇(∇·v) damps them without touching the divergence-free flow. Not
    with SPH: its ∇(∇·v) is not blind to grid-scale modes and the run stopped at 0.66 L/U (64²). Measured at
    Re 100, 64², 10 L/U (docs/validation.md, "Lagrangian cavity"): the mean density stays at +0.2…+0.3 %
    (the continuity density of an earlier scheme fell 1.4 % per L/U); the centreline profiles are 1.34 /
    1.16 % of U off the FD reference at 10 L/U and 0.67 / 0.46 % averaged over the last 2 L/U (issue 12's
    3 %; without the bulk viscosity 1.75 / 1.83 and 0.94 / 0.47 %); over the last 2 L/U the profiles change
    by up to 4.84 % of U within one L/U (6.31 % without; PySPH's TVF example at 64²: 7.34 %) and each
    frame's max deviation stays within 3.66 %: better, but **not steady** in the issue's sense (≤ 0.5 %
    per L/U, validation.STEADY_CHANGE).
    """
    if resolution < 4:
        raise ValueError("resolution must be >= 4 (particles across the cavity)")
    transported = re > 1.0 and frame == "lagrangian"
    if viscous_blend is None:
        viscous_blend = 0.0 if re <= 1.0 else 0.5 if re <= 100.0 and not transported else 1.0
    high_re = re > 100.0 and frame == "eulerian"
    if upwinding is None:
        upwinding = 2.0 if high_re else 0.0
    side = CHANNEL_WIDTH
    lid = re * WATER.nu / side
    dx = side / resolution
    sound = SoundSpeedEstimate(density_variation=0.01, velocity_scale=lid, length_scale=dx)
    c = sound_speed_estimate(sound.density_variation, lid, dx, WATER.nu, 0.0)
    dt = min(_scaled_dt(5e-5, resolution), AUTO["acoustic"] * H_OVER_DX * dx / c)
    corners = [WallSegment(start=(x - 0.5 * dx, y), end=(x + 0.5 * dx, y), count=1, volume=dx * dx)
               for x in (0.0, side) for y in (0.0, side)]
    h_over_dx = HIGH_RE_H_OVER_DX if high_re else TRANSPORTED_H_OVER_DX if transported else H_OVER_DX
    walls = _cavity_lattice_walls(side, dx, h_over_dx, lid) if transported else [
        WallSegment(start=(0.0, 0.0), end=(side, 0.0), count=resolution),
        WallSegment(start=(0.0, 0.0), end=(0.0, side), count=resolution),
        WallSegment(start=(side, 0.0), end=(side, side), count=resolution),
        *corners,
        WallSegment(start=(0.0, side), end=(side, side), count=resolution, velocity=(lid, 0.0)),
    ]
    return CaseSpec(
        name=f"cavity_re{re:g}",
        geometry=Geometry(
            fluid=[FluidBlock(origin=(0.0, 0.0), size=(side, side), counts=(resolution, resolution))],
            walls=walls,
        ),
        fluid=Fluid(rho0=WATER.rho0, nu=WATER.nu),
        eos=LinearEOS(sound_speed=sound),
        wall_force=RepulsiveForce(strength=(10.0 * lid) ** 2, cutoff=0.5 * dx)
        if frame == "lagrangian" and not transported else None,
        stabilisers=Stabilisers(bulk_viscosity=c * (h_over_dx * side / resolution))
        if transported and method != "sph" else Stabilisers(),
        discretisation=Discretisation(method=method, kernel="wendland_c2" if high_re else "cubic_spline",
                                      h_over_dx=h_over_dx, frame=frame,
                                      viscous_blend=viscous_blend, upwinding=upwinding,
                                      sph_pressure="symmetric" if transported and method == "sph" else "difference",
                                      wall_density="extrapolated" if high_re else "rest",
                                      transport_velocity=TransportVelocity() if transported else None,
                                      density="summation" if transported else "continuity"),
        time=TimeSpec(t_end=t_end, dt=dt),
        output=OutputSpec(every=max(1, round(0.05 / dt)), fields=["density", "pressure", "kind"]),
    )


GRAVITY = 9.81
H_OVER_DX_FREE_SURFACE = 1.3
COURANT_FREE_SURFACE = 0.35


def _tank_walls(length: float, height: float, dx: float, h_over_dx: float) -> list[WallSegment]:
    """Floor and two side walls of a tank [0, length] × [0, height] in rows of fixed particles on the
    fluid's lattice (at dx/2, 3dx/2, … behind each wall line), as many rows as the kernel support
    needs (3 up to h = 1.5 dx): a single row would leave the support of the fluid next to it cut, so
    the free-surface detector would flag the bed itself."""
    rows = max(3, math.ceil(SUPPORT * h_over_dx))
    walls = []
    for r in range(rows):
        off = (r + 0.5) * dx
        walls.append(WallSegment(start=(-rows * dx, -off), end=(length + rows * dx, -off),
                                 count=round(length / dx) + 2 * rows))
        for x_wall in (-off, length + off):
            walls.append(WallSegment(start=(x_wall, 0.0), end=(x_wall, height), count=round(height / dx)))
    return walls


def free_surface_case(name, *, method, fluid, walls, dx, depth, h_over_dx, courant, sound_speed_factor, t_end,
                      measures, output_interval):
    """The physics every free-surface preset shares (water under gravity in a tank of wall particles).

    Tait EOS (γ = 7, c0 = sound_speed_factor·√(g depth)), the free-surface condition p = 0 at the
    surface (coverage < 0.65), LJ wall force (D = 5 g depth, r0 = dx), δ-SPH (δ = 0.1) with the
    hydrostatic part removed (Fourtakas et al. 2019), Monaghan's artificial viscosity (α = 0.2)
    between fluid particles only, and the tensile clamp p ≥ 0; dt = courant·h/c0. SPH uses
    Monaghan's (1994) symmetric pressure term; FPM and CSPM reverse the self-coupling of their
    difference-form ∇p (``stable_self_coupling``: without it a particle beside a void compresses
    itself at rate c|Σ_j g_ij| and is launched, 2.68 √(gH0) after the dam break's impact, 1.88 with
    it). The measurements behind each choice are in ``dam_break`` and docs/validation.md.
    """
    c0 = sound_speed_factor * (GRAVITY * depth) ** 0.5
    dt = courant * h_over_dx * dx / c0
    return CaseSpec(
        name=name,
        geometry=Geometry(fluid=fluid, walls=walls),
        fluid=Fluid(rho0=1000.0, nu=0.0),
        eos=TaitEOS(sound_speed=c0, gamma=7.0),
        body_force=(0.0, -GRAVITY),
        wall_force=RepulsiveForce(strength=5.0 * GRAVITY * depth, cutoff=dx),
        free_surface=FreeSurface(threshold=0.65),
        stabilisers=Stabilisers(delta_sph=DeltaSPH(delta=0.1, correction="fourtakas"),
                                artificial_viscosity=ArtificialViscosity(alpha=0.2), tensile_clamp=True,
                                stable_self_coupling=method != "sph"),
        discretisation=Discretisation(method=method, h_over_dx=h_over_dx,
                                      sph_pressure="symmetric" if method == "sph" else "difference"),
        time=TimeSpec(t_end=t_end, dt=dt),
        output=OutputSpec(every=max(1, round(output_interval / dt)),
                          fields=["density", "pressure", "kind", "free_surface"], measures=measures),
    )


def still_water(method: Method = "fpm", width: Length = 1.0, depth: Length = 0.5, resolution: Resolution = 20,
                t_end: EndTime = 5.0) -> CaseSpec:
    """Water at rest in a tank (default 1 m × 0.5 m, 40×20 particles): it must stay at rest.

    ``resolution`` counts particles across the depth; the physics is the dam break's
    (``free_surface_case``), with the water in hydrostatic balance from the start and the tank
    walls 1.5 depth high. Measures: t* = t √(g/depth); a frame every 0.5 in t*. The checks (level,
    floor pressure ρ0 g H, speed, packing) are in tests/validation/test_still_water.py.
    """
    if resolution < 4:
        raise ValueError("resolution must be >= 4 (particles across the depth)")
    dx = depth / resolution
    across = round(width / dx)
    if not math.isclose(across * dx, width, rel_tol=1e-9):
        raise ValueError(f"width {width:g} m must be a whole number of spacings depth/resolution = {dx:g} m")
    return free_surface_case(
        "still_water", method=method,
        fluid=[FluidBlock(origin=(0.0, 0.0), size=(width, depth), counts=(across, resolution), hydrostatic=True)],
        walls=_tank_walls(width, 1.5 * depth, dx, H_OVER_DX_FREE_SURFACE), dx=dx, depth=depth,
        h_over_dx=H_OVER_DX_FREE_SURFACE, courant=COURANT_FREE_SURFACE, sound_speed_factor=10.0, t_end=t_end,
        measures=[NormalisedTime(scale=(depth / GRAVITY) ** 0.5)], output_interval=0.5 * (depth / GRAVITY) ** 0.5)


def dam_break(method: Method = "fpm", resolution: Resolution = 50, t_end: EndTime = 5.2, height: Length = 25.0,
              width: Length = 25.0, tank_length: Length = 125.0, sound_speed_factor: SoundSpeedFactor = 10.0,
              h_over_dx: SmoothingRatio = H_OVER_DX_FREE_SURFACE, courant: Courant = COURANT_FREE_SURFACE) -> CaseSpec:
    """Section 5.4: collapse of a water column (default the paper's square, H0 = 25 m, 50×50 particles).


    ``width`` and ``height`` are the column's, ``resolution`` counts particles across its width,
    ``tank_length`` is the floor from the back wall (x = 0). The paper gives only "216 virtual
    particles"; here the tank is 5 H0 long by default (the front passes 4 H0 at t* ≈ 2.5 and reaches
    the far wall at t* ≈ 3.3) and 3 H0 high. Measures: surge front over the width (Z = x/a of
    Martin & Moyce, SR of Table 1) and water height at the back wall over H0, against t* = t/√(H0/g).

    Stabilisers (measured, docs/validation.md): without any the run stops near t* = 0.87; with
    δ-SPH (δ = 0.1), Monaghan's artificial viscosity on approach (α = 0.2) and the tensile clamp
    p ≥ 0 it runs past the far-wall impact to t* = 8 (with h = 1.1 dx, α = 0.05 stopped at
    t* = 2.8, α = 0.1 at 3.8). SPH uses Monaghan's (1994) symmetric pressure term, as the SPH the
    paper compares with; the difference form stopped at t* = 0.8 (h = 1.1 dx).

    Free surface: coverage < 0.65 (the spec's default is 0.75). Measured: with 0.75 particles in
    small voids deep in the collapsing column are taken for surface (p = 0) and the column drains
    too fast; 0.65 brings HT within the paper's FPM errors at t* = 1.39 and 3.20 (h = 1.1 dx; at
    1.3 dx, 0.6 / 0.65 / 0.7 all meet 5 of the 8 Table 1 points).

    h = 1.3 dx (the paper states 1.1 dx for Sections 5.1–5.3 only) and dt = 0.35 h/c0 (``auto``
    takes 0.25; the measured limit is 0.5). Measured (docs/validation.md): with h = 1.1 dx the
    near-surface particles have too few neighbours, max |ρ/ρ0 − 1| reaches 0.18 against 0.05,
    and HT at t* = 2.10 is 0.542 against 0.571 (experiment 0.57).
    """
    if resolution < 4:
        raise ValueError("resolution must be >= 4 (particles across the water column)")
    dx = width / resolution
    up = round(height / dx)
    if not math.isclose(up * dx, height, rel_tol=1e-9):
        raise ValueError(f"height {height:g} m must be a whole number of spacings width/resolution = {dx:g} m")
    if tank_length < width + 2.0 * dx:
        raise ValueError("tank_length must exceed the column width by two spacings at least")
    return free_surface_case(
        "dam_break", method=method,
        fluid=[FluidBlock(origin=(0.0, 0.0), size=(width, height), counts=(resolution, up), hydrostatic=True)],
        walls=_tank_walls(tank_length, 3.0 * height, dx, h_over_dx), dx=dx, depth=height, h_over_dx=h_over_dx,
        courant=courant, sound_speed_factor=sound_speed_factor, t_end=t_end,
        measures=[SurgeFront(wall_x=0.0, scale=width),
                  WaterHeight(wall_x=0.0, width=2.0 * dx, floor_y=0.0, scale=height),
                  NormalisedTime(scale=(height / GRAVITY) ** 0.5)],
        output_interval=0.05 * (height / 25.0) ** 0.5)


def taylor_green(re: Reynolds = 100.0, method: Method = "fpm", resolution: Resolution = 50,
                 t_end: EndTime = 2.0) -> CaseSpec:
    """Taylor–Green vortex on the periodic unit square, U = 1 m/s, ρ0 = 1 kg/m³, ν = 1/Re, Lagrangian.

    Velocity and pressure start from the exact field (references.taylor_green_velocity;
    p = −U²(cos 4πx + cos 4πy)/4). Linear EOS with c = 10 U (M = 0.1). The moving particles
    cluster along the stagnation lines: particle shifting (Lind et al. 2012) keeps them
    spread; the viscous term is the direct Laplacian (viscous_blend = 1): the nested term
    cannot see the grid-scale modes the shifting feeds.
    """
    if resolution < 10:
        raise ValueError("resolution must be >= 10 (particles along each side)")
    speed, side = 1.0, 1.0
    k = "2*pi"
    return CaseSpec(
        name=f"taylor_green_re{re:g}",
        geometry=Geometry(
            fluid=[FluidBlock(origin=(0.0, 0.0), size=(side, side), counts=(resolution, resolution),
                              velocity=(f"-cos({k}*x)*sin({k}*y)", f"sin({k}*x)*cos({k}*y)"),
                              pressure="-0.25*(cos(4*pi*x) + cos(4*pi*y))")],
            periodic=((0.0, side), (0.0, side)),
        ),
        fluid=Fluid(rho0=1.0, nu=speed * side / re),
        eos=LinearEOS(sound_speed=10.0 * speed),
        stabilisers=Stabilisers(particle_shifting=ParticleShifting()),
        discretisation=Discretisation(method=method, h_over_dx=H_OVER_DX, viscous_blend=1.0),
        time=TimeSpec(t_end=t_end),
        output=OutputSpec(every=max(1, round(0.1 / (AUTO["acoustic"] * H_OVER_DX * side / resolution / 10.0))),
                          fields=["density", "pressure"], vtu=False),
    )


DROP_RATE = -100.0
"""A in v = (A x, −A y), 1/s (Monaghan 1994: v = (−100x, 100y))."""


def elliptical_drop(method: Method = "fpm", resolution: Resolution = 40, t_end: EndTime = 0.0076) -> CaseSpec:
    """Monaghan's (1994) elliptical drop: a free disc of radius 1 m, v = (−100x, 100y), inviscid.

    ``resolution``: particles per metre of radius (40: dx = 0.025 m). ρ0 = 1 kg/m³, Tait EOS
    (γ = 7) with c = 1400 m/s, as PySPH's example (the top speed grows from 100 to 137 m/s,
    M ≤ 0.1). The drop starts in the pressure the analytic flow needs, p = ρ0 A²/2 (1 − r²)
    (references.elliptical_drop_pressure), not from p = 0 (an acoustic start-up). Free
    surface p = 0 (coverage < 0.75); h = 1.3 dx.
    """
    if resolution < 5:
        raise ValueError("resolution must be >= 5 (particles per metre of radius)")
    rho0, radius = 1.0, 1.0
    dx = radius / resolution
    return CaseSpec(
        name="elliptical_drop",
        geometry=Geometry(fluid=[FluidDisc(centre=(0.0, 0.0), radius=radius, spacing=dx,
                                           velocity=(f"{DROP_RATE:g}*x", f"{-DROP_RATE:g}*y"),
                                           pressure=elliptical_drop_pressure(rho0, DROP_RATE, radius))]),
        fluid=Fluid(rho0=rho0, nu=0.0),
        eos=TaitEOS(sound_speed=1400.0, gamma=7.0),
        free_surface=FreeSurface(),
        discretisation=Discretisation(method=method, h_over_dx=1.3),
        time=TimeSpec(t_end=t_end),
        output=OutputSpec(every=100, fields=["density", "pressure", "free_surface"], vtu=False),
    )


PRESETS: dict[str, Callable[..., CaseSpec]] = {
    "dam_break": dam_break,
    "still_water": still_water,
    "poiseuille": poiseuille,
    "couette": couette,
    "cavity": cavity,
    "taylor_green": taylor_green,
    "elliptical_drop": elliptical_drop,
}


def preset_names() -> list[str]:
    return sorted(PRESETS)


_STRICT = ConfigDict(strict=True)  # "20" is not a resolution, 20.0 neither; 20 is a valid Reynolds number


def preset(name: str, **params) -> CaseSpec:
    """The spec of a named case with the paper's parameters, overridden by ``params``.

    Every parameter is checked against its type and bounds (strictly: no string is read as a
    number) before the preset builds anything; a bad one is a ValidationError naming it.
    """
    try:
        make = PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {preset_names()}") from None
    allowed = inspect.signature(make).parameters
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(f"preset {name!r} takes {sorted(allowed)}; unknown: {unknown}")
    return validate_call(make, config=_STRICT)(**params)


def preset_parameters(name: str) -> dict[str, object]:
    """The parameters of a preset and their defaults."""
    preset(name)  # validates the name
    return {k: p.default for k, p in inspect.signature(PRESETS[name]).parameters.items()}
