"""Case specifications: a case is data (pydantic), validated before anything runs.

Units are SI throughout (m, s, kg). Every setting that does not apply to a scene is
rejected rather than silently ignored (``extra="forbid"`` plus cross-field checks).
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    PlainValidator,
    PositiveInt,
    Tag,
    WithJsonSchema,
    model_validator,
)

from .expressions import MAX_LENGTH, checked

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Vec2 = tuple[FiniteFloat, FiniteFloat]
Interval = tuple[FiniteFloat, FiniteFloat]


def _initial_value(value: object) -> float | str:
    """A finite number, or a safe arithmetic expression of x, y (m) and t0 (s) (:mod:`fpm_core.expressions`)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise ValueError("the number must be finite")
        return float(value)
    if isinstance(value, str) and value.strip():
        return checked(value)
    raise ValueError("expected a finite number or an expression of x, y, t0 such as \"-100*x\"")


InitialValue = Annotated[float | str, PlainValidator(_initial_value),
                         WithJsonSchema({"anyOf": [{"type": "number"}, {"type": "string", "maxLength": MAX_LENGTH}]})]
"""One error per bad value (a plain union would report a float error beside the expression's)."""
InitialVelocity = tuple[InitialValue, InitialValue]
"""Initial velocity (m/s): two numbers, or expressions such as ("-100*x", "100*y")."""
MAX_LATTICE_POINTS = 4_000_000
"""Lattice points a disc or polygon may cover (its bounding box): refused before any array is made
(counting its particles builds the lattice: 64 MB at this size, in the service's request check too)."""

FIELD_NAMES = ("density", "pressure", "kind", "volume", "free_surface", "condition")
"""Optional per-particle output fields; ``position`` and ``velocity`` are always written."""


class _Model(BaseModel):
    # Every float finite: an overflowing value (1e308 squared) is an error, never inf (JSON null).
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class _InitialFields(_Model):
    """The initial state of a fluid part: velocity and pressure, numbers or expressions of x, y."""

    velocity: InitialVelocity = (0.0, 0.0)
    pressure: InitialValue = 0.0
    """Initial pressure above p(ρ0), Pa (ρ follows from the EOS); e.g. "5000*(1 - x**2 - y**2)"."""
    hydrostatic: bool = False
    """Start in hydrostatic balance under the body force F: p from dp/dd = ρ(p) |F|
    (physics.hydrostatic_pressure), d the depth along F below the part's highest point against F (a
    block's or polygon's highest corner, a disc's rim, a mesh's highest node), ρ from the EOS, mass ρ ΔV.
    Each part is its own body of water: parts stacked into one need their own pressure instead."""

    @model_validator(mode="after")
    def _one_pressure(self):
        if self.hydrostatic and self.pressure != 0.0:
            raise ValueError("a hydrostatic fluid part sets its own pressure: give hydrostatic or pressure, not both")
        return self


class FluidBlock(_InitialFields):
    """A rectangle of fluid particles on the centres of an ``counts[0] x counts[1]`` grid."""

    kind: Literal["block"] = "block"
    origin: Vec2
    size: tuple[PositiveFloat, PositiveFloat]
    counts: tuple[PositiveInt, PositiveInt]
    jitter: float = Field(0.0, ge=0.0, le=0.45)
    """Random displacement of every particle, uniform in ±jitter·dx per axis (a disordered start)."""
    seed: int = 0

    @property
    def spacing(self) -> float:
        return self.size[0] / self.counts[0]

    @model_validator(mode="after")
    def _square_cells(self) -> "FluidBlock":
        dx, dy = self.size[0] / self.counts[0], self.size[1] / self.counts[1]
        if not math.isclose(dx, dy, rel_tol=1e-9):
            raise ValueError(f"particle spacing must be equal along x and y (got {dx:g} and {dy:g} m)")
        return self


class MeshFluid(_InitialFields):
    """Fluid particles at the cell centres of a 2D mesh file (Section 2.1); volume = cell area."""

    kind: Literal["mesh"] = "mesh"
    path: str = Field(min_length=1)


class FluidDisc(_InitialFields):
    """Fluid particles on a square lattice of spacing ``spacing`` inside a disc, volume spacing².

    The lattice is centred on the disc (points at centre + (i + ½, j + ½)·spacing), so the disc
    holds about π radius²/spacing² particles and is symmetric about both axes through its centre.
    """

    kind: Literal["disc"] = "disc"
    centre: Vec2
    radius: PositiveFloat
    spacing: PositiveFloat
    inner_radius: NonNegativeFloat = 0.0
    """> 0: an annulus, the lattice points with inner_radius ≤ |x − centre| < radius (the gap of a Couette cell)."""

    @model_validator(mode="after")
    def _resolved(self) -> "FluidDisc":
        if self.radius < self.spacing:
            raise ValueError(f"disc radius {self.radius:g} m is below its particle spacing {self.spacing:g} m")
        if self.radius - self.inner_radius < self.spacing:
            raise ValueError(f"the annulus {self.inner_radius:g}..{self.radius:g} m is narrower than its particle "
                             f"spacing {self.spacing:g} m")
        across = 2.0 * self.radius / self.spacing
        if across * across > MAX_LATTICE_POINTS:  # a product, not **: a huge ratio is inf, not OverflowError
            raise ValueError(f"a disc of radius {self.radius:g} m at spacing {self.spacing:g} m covers more than "
                             f"{MAX_LATTICE_POINTS} lattice points")
        return self


class FluidPolygon(_InitialFields):
    """Fluid particles on a square lattice of spacing ``spacing`` inside a simple polygon, volume spacing².

    Lattice points at (i + ½, j + ½)·spacing from the lower left corner of the bounding box; a
    point is inside by the even–odd rule. Vertices in order (either sense), not repeated at the end.
    """

    kind: Literal["polygon"] = "polygon"
    vertices: list[Vec2] = Field(min_length=3, max_length=1000)
    spacing: PositiveFloat

    @model_validator(mode="after")
    def _non_degenerate(self) -> "FluidPolygon":
        xs, ys = zip(*self.vertices)
        area = 0.5 * abs(sum(xs[i] * ys[i - 1] - xs[i - 1] * ys[i] for i in range(len(xs))))
        cell = self.spacing * self.spacing
        if not area >= cell:  # NaN (an overflowing area) included
            raise ValueError(f"polygon area {area:g} m² is below one particle's (spacing² = {cell:g} m²)")
        cells = ((max(xs) - min(xs)) / self.spacing + 1) * ((max(ys) - min(ys)) / self.spacing + 1)
        if cells > MAX_LATTICE_POINTS:
            raise ValueError(f"the polygon's bounding box covers more than {MAX_LATTICE_POINTS} lattice points")
        return self


Slip = Annotated[Literal["no_slip", "free_slip", "no_slip_extrapolated"], Field(description=(
    "no_slip: the wall particles carry their velocity into every gradient (the fluid sticks); free_slip: their "
    "velocity along the wall is that of the fluid next to them (extrapolated as the wall pressure is), across it "
    "the wall's own, so the wall exerts no shear; no_slip_extrapolated: 2 v_wall minus that fluid velocity "
    "(Adami et al. 2012, Eqs. 22-23), for rows outside the wall line: the fluid's profile continued through the "
    "wall so that it is v_wall on the line (physics.wall_velocity)"))]


def _check_tangential(velocity, directions, what: str) -> None:
    """Wall particles stay where they are: a prescribed velocity may only slide along every piece of the wall."""
    speed = math.hypot(*velocity)
    for k, (dx, dy) in enumerate(directions):
        across = abs(velocity[0] * dy - velocity[1] * dx) / math.hypot(dx, dy)
        if across > 1e-9 * speed:
            piece = f" (piece {k})" if len(directions) > 1 else ""
            raise ValueError(f"{what}: the velocity {tuple(velocity)} crosses the wall{piece} at {across:.4g} m/s; "
                             "wall particles are fixed, so a wall velocity can only slide along the wall (a moving "
                             "lid or plate), not push into the fluid")


class WallSegment(_Model):
    """A row of fixed virtual particles from ``start`` to ``end`` (Section 5.1).

    ``include_ends``: particles at both end points (spacing = length/(count-1)); otherwise
    at the centres of ``count`` equal sub-intervals (spacing = length/count), which lines a
    wall up with a periodic fluid block. ``velocity`` is the prescribed wall velocity
    (moving plate, cavity lid). ``volume`` defaults to spacing². A fluid particle that crosses
    the segment stops the run.
    """

    kind: Literal["segment"] = "segment"
    start: Vec2
    end: Vec2
    count: PositiveInt
    include_ends: bool = False
    velocity: Vec2 = (0.0, 0.0)
    volume: PositiveFloat | None = None
    slip: Slip = "no_slip"

    @model_validator(mode="after")
    def _non_degenerate(self) -> "WallSegment":
        if self.start == self.end:
            raise ValueError("wall segment has zero length")
        if self.include_ends and self.count < 2:
            raise ValueError("a wall with include_ends needs count >= 2")
        _check_tangential(self.velocity, [(self.end[0] - self.start[0], self.end[1] - self.start[1])], "segment")
        return self


class WallCircle(_Model):
    """Fixed virtual particles on a circle or an arc (a cylinder, a curved tank), ``count`` of them at
    the centres of equal sub-arcs from ``start_angle`` to ``end_angle`` (radians, anticlockwise from +x).

    ``angular_velocity`` (rad/s, anticlockwise) turns the wall in place: its particles stay where they
    are and carry the velocity ω × (x − centre), along the wall (a rotating cylinder); ``volume``
    defaults to spacing², spacing the arc length between neighbours.
    """

    kind: Literal["circle"] = "circle"
    centre: Vec2
    radius: PositiveFloat
    count: PositiveInt = Field(le=10_000_000)
    start_angle: FiniteFloat = 0.0
    end_angle: FiniteFloat = 2.0 * math.pi
    angular_velocity: FiniteFloat = 0.0
    volume: PositiveFloat | None = None
    slip: Slip = "no_slip"

    @model_validator(mode="after")
    def _arc(self) -> "WallCircle":
        if not 0.0 < self.end_angle - self.start_angle <= 2.0 * math.pi + 1e-12:
            raise ValueError("the arc needs start_angle < end_angle <= start_angle + 2π")
        return self


class WallPolyline(_Model):
    """Fixed virtual particles along a polyline through ``points`` (``closed``: back to the first).

    Each piece of length L carries round(L/spacing) (at least one) equal sub-intervals with a
    particle at every vertex, so corners are lined; the last point of an open line is included.
    """

    kind: Literal["polyline"] = "polyline"
    points: list[Vec2] = Field(min_length=2, max_length=10_000)
    spacing: PositiveFloat
    closed: bool = False
    velocity: Vec2 = (0.0, 0.0)
    volume: PositiveFloat | None = None
    slip: Slip = "no_slip"

    def piece_counts(self) -> list[int]:
        """Particles on each piece (its start vertex included, its end vertex not)."""
        pts = self.points + (self.points[:1] if self.closed else [])
        return [max(1, round(math.dist(a, b) / self.spacing)) for a, b in zip(pts[:-1], pts[1:])]

    @property
    def count(self) -> int:
        return sum(self.piece_counts()) + (0 if self.closed else 1)

    @model_validator(mode="after")
    def _pieces(self) -> "WallPolyline":
        pts = self.points + (self.points[:1] if self.closed else [])
        if any(a == b for a, b in zip(pts[:-1], pts[1:])):
            raise ValueError("the polyline repeats a point: a piece of zero length")
        if self.closed and len(self.points) < 3:
            raise ValueError("a closed polyline needs at least 3 points")
        total = sum(math.dist(a, b) for a, b in zip(pts[:-1], pts[1:]))
        if total / self.spacing > 10_000_000:
            raise ValueError("the polyline would hold more than 10 000 000 particles")
        _check_tangential(self.velocity, [(b[0] - a[0], b[1] - a[1]) for a, b in zip(pts[:-1], pts[1:])], "polyline")
        return self


def _kind_or(default: str):
    def kind(value) -> str:
        if isinstance(value, dict):
            return value.get("kind", default)
        return getattr(value, "kind", default)
    return kind


FluidPart = Annotated[
    Annotated[FluidBlock, Tag("block")] | Annotated[MeshFluid, Tag("mesh")] | Annotated[FluidDisc, Tag("disc")]
    | Annotated[FluidPolygon, Tag("polygon")],
    Discriminator(_kind_or("block")),
]
Wall = Annotated[
    Annotated[WallSegment, Tag("segment")] | Annotated[WallCircle, Tag("circle")]
    | Annotated[WallPolyline, Tag("polyline")],
    Discriminator(_kind_or("segment")),
]


class Geometry(_Model):
    fluid: list[FluidPart] = Field(min_length=1)
    walls: list[Wall] = []
    periodic: tuple[Interval | None, Interval | None] = (None, None)
    """Per axis: ``None`` or the periodic interval ``(lo, hi)`` (Section 5.1)."""

    @model_validator(mode="after")
    def _periodic_intervals(self) -> "Geometry":
        for axis, box in enumerate(self.periodic):
            if box is not None and not box[1] > box[0]:
                raise ValueError(f"periodic interval on axis {axis} must have hi > lo, got {box}")
        return self


class Fluid(_Model):
    rho0: PositiveFloat = Field(description="reference density, kg/m³")
    nu: NonNegativeFloat = Field(0.0, description="kinematic viscosity, m²/s (0: inviscid, no viscous pass)")


class SoundSpeedEstimate(_Model):
    """Eq. 28 (Morris et al. 1997): c² = max(V²/δ, νV/(δL), FL/δ)."""

    density_variation: PositiveFloat = Field(le=0.1, description="allowed |ρ/ρ0 − 1| (δ)")
    velocity_scale: PositiveFloat
    length_scale: PositiveFloat


class _EOSBase(_Model):
    sound_speed: PositiveFloat | SoundSpeedEstimate


class LinearEOS(_EOSBase):
    """Eq. 26: p = c² ρ."""

    kind: Literal["linear"] = "linear"


class TaitEOS(_EOSBase):
    """Eq. 25: p = B((ρ/ρ0)^γ − 1), B = ρ0 c² / γ."""

    kind: Literal["tait"] = "tait"
    gamma: PositiveFloat = 7.0


class RepulsiveForce(_Model):
    """Lennard-Jones-type wall force of Section 5.1 (Liu & Liu 2003, Monaghan 1994).

    f = D [(r0/r)^n1 − (r0/r)^n2] r_vec / r² for r < r0, per unit mass, along the line of
    centres of a fluid particle and a wall particle.
    """

    strength: PositiveFloat = Field(description="D, m²/s²")
    cutoff: PositiveFloat = Field(description="r0, m: at rest no fluid particle should be closer (a start where "
                                              "it would move one a quarter spacing in a step is refused)")
    n1: PositiveInt = 12
    n2: PositiveInt = 4

    @model_validator(mode="after")
    def _exponents(self) -> "RepulsiveForce":
        if self.n1 <= self.n2:
            raise ValueError("n1 must exceed n2 for a repulsive force")
        return self


class FreeSurface(_Model):
    """Free-surface particles (coverage below ``threshold``) get the dynamic condition p = p(ρ0)
    (0 for Tait) at the surface, half a spacing out along their normal: under a body force their
    own p is that of the layer above them (physics.surface_pressure), with the density of that p.

    Coverage is the smallest eigenvalue of Σ_j (x_j − x_i) ⊗ ∇_i W_ij ΔV_j (Marrone et al.
    2010): ≈ 1 with a full kernel support, ≈ 0.5 on a flat surface, → 0 for isolated particles.
    """

    threshold: float = Field(0.75, gt=0.0, lt=1.0)
    condition: Literal["imposed", "implicit"] = "imposed"
    """``"imposed"``: the surface particles' p (and ρ) are set as above, Dρ/Dt = 0 there. ``"implicit"``
    (symmetric SPH pressure only): the particles are flagged (diagnostics, shifting) but keep the p of
    their density, except that one below ρ0 is held at ρ0 and p(ρ0) (no tension at a surface; a splash
    would otherwise thin out): Monaghan's symmetric ∇p holds p = 0 outside the fluid by itself (Colagrossi, Antuono &
    Le Touzé 2009), and imposing it as well leaves the surface particles no pressure to resist closing
    up on the row below (the SPH still water sank 4.4 % of H by t* = 100, docs/validation.md)."""
    scan: bool = False
    """Marrone et al. (2010) second step: keep a candidate (coverage ≥ 0.2) only if the umbrella
    region h ahead of it along its outward normal holds no neighbour (2D). Without it, particles
    in small interior voids of a disordered flow are flagged and get p = p(ρ0)."""
    connected_air: bool = False
    """Clear a candidate whose support is full (Σ_j W_ij ΔV_j⁰ ≥ 0.95) unless air connected to the
    outside lies within 1.5 dx of it (physics.connected_air_surface: a flood fill over a grid of
    the points farther than dx from every particle). Clears the candidates of clumped patches
    inside a calm bulk, whose moment matrix is anisotropic although their support is full. Not
    with periodic axes."""


class DeltaSPH(_Model):
    """Density diffusion δ h c Σ_j ψ_ij x_ji·∇_i W_ij / r² ΔV_j over fluid j (Molteni & Colagrossi 2009).

    ``correction`` sets ψ_ij. ``"none"``: 2(ρ_j − ρ_i), which under gravity diffuses the
    hydrostatic density gradient towards the free surface (held at ρ0) and the water sinks.
    ``"fourtakas"`` (Fourtakas et al. 2019, as DualSPHysics): 2[(ρ_j − ρ_i) − (ρ_j^H − ρ_i^H)], the
    hydrostatic difference ρ_i F·x_ji / c_i² removed (c_i² = dp/dρ at ρ_i); F without its
    components along periodic axes (no pressure gradient holds those), so no effect in a periodic
    channel or without a body force. ``"antuono"`` (Antuono et al. 2010): 2(ρ_j − ρ_i) − (∇ρ_i + ∇ρ_j)·x_ji with the
    renormalised (FPM or CSPM) ∇ρ, which removes any linear density field; the walls' ρ in that ∇ρ is
    the one of their extrapolated pressure (with ρ0 a wall row under a hydrostatic column is a jump of
    ρ − ρ0 across one spacing, and still water 40×20 sank 24 % by t* = 30, docs/validation.md).
    """

    delta: PositiveFloat = Field(0.1, le=1.0)
    correction: Literal["fourtakas", "antuono", "none"] = "fourtakas"


class ArtificialViscosity(_Model):
    """Monaghan (1992): −Σ_j m_j Π_ij ∇_i W_ij, Π_ij = −α c h v_ij·x_ij / (ρ̄ (r² + 0.01 h²)) on approach."""

    alpha: PositiveFloat = Field(0.02, le=1.0)
    """α between fluid particles."""
    wall_alpha: NonNegativeFloat = Field(0.0, le=1.0)
    """α between fluid and wall particles (0: none). There it acts as a bed friction (with 0.2 the 2:1
    dam-break front trails Martin & Moyce by 2 a at T = 9.2), so it is off unless a scene asks."""


class DensityReinitialisation(_Model):
    """Shepard filter every ``every`` steps: ρ_i = Σ_j ρ_j W_ij ΔV_j / Σ_j W_ij ΔV_j over fluid j."""

    every: PositiveInt = 30


class ParticleShifting(_Model):
    """Lind et al. (2012) shifting, δr = −A h |v| dt ∇C (Skillen et al. 2013); with a free surface as ``surface`` says.

    The velocity is carried to the new position with the first-order Taylor term δr·∇v.
    """

    strength: PositiveFloat = Field(2.0, le=10.0, description="A (Skillen et al. use 2)")
    surface: Literal["interior", "tangential"] = "interior"
    """With a free surface: shift only the particles off it ("interior"), or every particle, those on the surface
    and with a surface neighbour within 2h along the surface only (the component along the kernel-gradient
    normal removed; Lind et al. 2012, "tangential")."""


class Stabilisers(_Model):
    """Literature stabilisers, each off unless a scene switches it on (their cost is measured)."""

    delta_sph: DeltaSPH | None = None
    artificial_viscosity: ArtificialViscosity | None = None
    density_reinitialisation: DensityReinitialisation | None = None
    particle_shifting: ParticleShifting | None = None
    tensile_clamp: bool = False
    """p ≥ p(ρ0) (0 for Tait): no tension, the usual cure of clumping where a breaking front stretches."""
    stable_self_coupling: bool = False
    """Reverse the self-coupling of the difference-form ∇p (physics._self_coupling_factor): where a
    particle's support is lopsided, Eqs. 20a/20b with the same gradient let its own density grow at
    rate c|Σ_j g_ij| (a particle next to a void compresses itself in a few dozen steps); the added
    force 2(p_i − p̂_i) Σ_j g_ij/ρ_i, zero for a linear pressure field, turns that into an oscillation.
    Not with the symmetric SPH pressure term (stable by construction)."""
    bulk_viscosity: NonNegativeFloat = 0.0
    """Kinematic bulk viscosity ζ/ρ in m²/s (0: none): Dv/Dt += (ζ/ρ) ∇(∇·v) (physics.bulk_viscosity). It acts
    on the divergence only, so it damps sound and leaves a divergence-free flow as it is (a gradient, taken up
    by the pressure); for a weakly compressible scene whose standing sound waves the viscosity damps too slowly
    (the Lagrangian cavity's lowest mode, period 2l/c). Explicit: keep ζ/ρ below about 0.125 h²/dt."""


class SurgeFront(_Model):
    """Diagnostic ``surge_front``: (max x of fluid particles + dx/2 − wall_x) / scale."""

    kind: Literal["surge_front"] = "surge_front"
    wall_x: FiniteFloat
    scale: PositiveFloat


class WaterHeight(_Model):
    """Diagnostic ``water_height``: (max y + dx/2 − floor_y) / scale of fluid particles in [wall_x, wall_x + width)."""

    kind: Literal["water_height"] = "water_height"
    wall_x: FiniteFloat
    width: PositiveFloat
    floor_y: FiniteFloat
    scale: PositiveFloat


class NormalisedTime(_Model):
    """Diagnostic ``t_star``: t / scale (e.g. √(H0/g) for the dam break)."""

    kind: Literal["normalised_time"] = "normalised_time"
    scale: PositiveFloat


Measure = Annotated[SurgeFront | WaterHeight | NormalisedTime, Field(discriminator="kind")]


class TransportVelocity(_Model):
    """Adami, Hu & Adams (2013): particles move with ṽ = v + ½ dt (−∇p_b/ρ) instead of v (Lagrangian frame).

    A constant background pressure p_b pushes each particle towards where its neighbours are sparse
    (∇1 in the sum form of the method's own gradient, zero on a uniform lattice), which keeps moving
    particles evenly spaced; the momentum equation gains the artificial stress ∇·(ρ v⊗(ṽ − v))/ρ (Eq. 8)
    and the continuity equation −ρ∇·(ṽ − v). p_b does not enter the pressure.
    """

    background_pressure: PositiveFloat | None = None
    """p_b in Pa; None: ρ0 c² (Adami et al.'s and PySPH's choice, p_b = p0)."""


class Discretisation(_Model):
    method: Literal["fpm", "cspm", "sph"] = "fpm"
    kernel: Literal["cubic_spline", "wendland_c2", "wendland_c4"] = "cubic_spline"
    """The basis W (fpm_core/kernels.py), support 2h: the cubic spline of Eq. 29, or Wendland's C2 or C4."""
    h_over_dx: PositiveFloat = Field(1.1, le=3.0)
    sph_pressure: Literal["difference", "symmetric"] = "difference"
    """SPH only: ∇p as Σ_j (p_j − p_i) ∇W ΔV_j (Eq. 14, difference form) or Monaghan's (1994)
    momentum-conserving Σ_j m_j (p_i/ρ_i² + p_j/ρ_j²) ∇W (the SPH of Table 1 and Fig. 9)."""
    frame: Literal["lagrangian", "eulerian"] = "lagrangian"
    """Particles move with the flow, or stay fixed with the convective terms added (Section 2.1:
    "These particles can be fixed in an Eulerian frame or move in a Lagrangian frame")."""
    viscous_blend: float = Field(0.0, ge=0.0, le=1.0)
    """Viscous term = (1 − b)·nested (Eq. 21, the paper's) + b·μ∇²v by the direct Laplacian of
    the kernel-weighted quadratic fit: exact on quadratic fields, and it damps the grid-scale
    zig-zag modes that the nested operator cannot see; its ∇(∇·v)/3 part is dropped (weakly
    compressible flow)."""
    upwinding: float = Field(0.0, ge=0.0, le=2.0)
    """Eulerian frame only: weight θ of an upwind-biased dissipation added to the convective terms
    (physics.upwind_dissipation): θ Σ_j |v_i·g_ij| of the jump each field keeps after a linear
    reconstruction, a third-order term ~ |v| dx³ ∂⁴ that damps the grid-scale modes a lid corner
    excites at cell Reynolds numbers U dx/ν of 10 and more (0: central, the paper's)."""
    wall_density: Literal["rest", "extrapolated"] = "rest"
    """Eulerian frame only: the walls' ρ in ∇ρ of the convective term −v·∇ρ: ρ0 ("rest"), or the ρ
    of their extrapolated pressure ("extrapolated"). With ρ0 the gradient next to a wall is off by
    (ρ − ρ0)/dx and the mass is not kept (cavity Re 400, 64²: mean ρ −2.4 % over 30 L/U). The
    Lagrangian frame forms ∇ρ only for δ-SPH's Antuono correction, which always takes the walls' ρ
    from their pressure (``DeltaSPH``)."""
    transport_velocity: TransportVelocity | None = None
    """Lagrangian frame only: move the particles with Adami et al.'s (2013) transport velocity."""
    density: Literal["continuity", "summation"] = "continuity"
    """ρ of the fluid particles from the continuity equation (Eq. 20a, the paper's) or, Lagrangian frame
    only, from their positions after every drift (physics.summation_density): ρ_i = m_i Σ_j W_ij ΔV_j⁰/ΔV_i⁰
    over fluid and wall particles, self included, Adami et al.'s (2013) m_i Σ_j W_ij. It keeps the mass
    where moving particles' continuity equation does not (the Lagrangian cavity, docs/validation.md);
    not with a free surface (a cut support reads as expansion), a stabiliser that changes Dρ/Dt, or a start
    pressure (each particle would keep it as a fixed offset wherever it moves)."""
    gradient_weight_precision: Literal["float64", "float32"] = "float64"
    """Storage of the per-pair gradient weights g_ij, the largest array of a run (16 B per active pair in
    float64: ~200 of the ~860 B per particle at 10⁶ particles): formed in float64, stored and read as float32
    they take ~100 B/particle less. Measured against float64 (docs/performance.md, compact pair storage): channel and
    cavity errors within 1e-9 of the peak velocity, the dam break's front at t* = 1.39 within 0.0013 H0; the
    step costs the same."""
    continuity: Literal["method", "kernel"] = "method"
    """∇·v of the continuity equation (Eq. 20a): the method's own corrected gradient (the paper's) or, FPM and
    CSPM with moving particles, the kernel form Dρ_i/Dt = ρ_i Σ_j (v_i − v_j)·∇_i W_ij ΔV_j, the rate at which
    the particles' number density Σ_j W_ij ΔV_j changes (physics.kernel_continuity). A corrected divergence is
    exact for a linear v but blind to particle-scale motions that pack particles, so in a thin layer (every
    support cut) they clump with no pressure to stop them (docs/method.md, "Clumping in thin layers")."""


class TimeSpec(_Model):
    t_end: PositiveFloat
    dt: PositiveFloat | Literal["auto"] = "auto"


class CheckpointSpec(_Model):
    """When a run saves the state it can continue from exactly (``run(..., resume=True)``).

    A checkpoint is written every ``every_steps`` steps and/or every ``every_seconds`` of wall
    time, whichever comes first, and at the end of a run that had one (so it can be continued
    to a later ``t_end``). The default, every 60 s, writes none for a run shorter than a minute:
    continuing such a run starts it again, to the same frames (runs are deterministic).
    """

    every_steps: PositiveInt | None = None
    every_seconds: PositiveFloat | None = 60.0

    @model_validator(mode="after")
    def _some_interval(self) -> "CheckpointSpec":
        if self.every_steps is None and self.every_seconds is None:
            raise ValueError("output.checkpoint needs every_steps or every_seconds (or set checkpoint to null)")
        return self


class OutputSpec(_Model):
    every: PositiveInt = Field(100, description="steps between frames (the initial state is frame 0)")
    fields: list[Literal[FIELD_NAMES]] = ["density", "pressure", "kind"]  # type: ignore[valid-type]
    vtu: bool = True
    measures: list[Measure] = []
    checkpoint: CheckpointSpec | None = CheckpointSpec()
    """null: no checkpoints, and a resume starts again from t = 0."""


class CaseSpec(_Model):
    """A complete case: geometry, fluid, EOS, forces, discretisation, time and output."""

    name: str = Field("case", min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.\-]+$")
    geometry: Geometry
    fluid: Fluid
    eos: Annotated[LinearEOS | TaitEOS, Field(discriminator="kind")]
    body_force: Vec2 = Field((0.0, 0.0), description="acceleration, m/s² (gravity included)")
    wall_force: RepulsiveForce | None = None
    free_surface: FreeSurface | None = None
    stabilisers: Stabilisers = Stabilisers()
    discretisation: Discretisation = Discretisation()
    time: TimeSpec
    output: OutputSpec = OutputSpec()

    @model_validator(mode="after")
    def _applies(self) -> "CaseSpec":
        if self.wall_force is not None and not self.geometry.walls:
            raise ValueError("wall_force is set but the geometry has no walls")
        if len(set(self.output.fields)) != len(self.output.fields):
            raise ValueError("output.fields lists a field twice")
        if any(part.hydrostatic for part in self.geometry.fluid) and not any(self.body_force):
            raise ValueError("a hydrostatic fluid part needs a body force")
        if self.discretisation.frame == "eulerian" and (self.free_surface or self.wall_force):
            raise ValueError("free_surface and wall_force need moving particles (discretisation.frame = lagrangian)")
        eulerian_only = {"upwinding": self.discretisation.upwinding > 0.0,
                         "wall_density": self.discretisation.wall_density != "rest"}
        for name, used in eulerian_only.items():
            if used and self.discretisation.frame != "eulerian":
                raise ValueError(f"discretisation.{name} applies to the Eulerian frame only (convective terms)")
        if self.discretisation.transport_velocity is not None:
            if self.discretisation.frame != "lagrangian":
                raise ValueError("discretisation.transport_velocity moves particles: it needs frame = lagrangian "
                                 "(fixed particles have no transport velocity)")
            if self.free_surface is not None:
                raise ValueError("discretisation.transport_velocity has no free-surface treatment (the background "
                                 "pressure would spread the surface): leave it out with free_surface")
            if self.stabilisers.particle_shifting is not None:
                raise ValueError("discretisation.transport_velocity and stabilisers.particle_shifting both move "
                                 "particles off the flow: choose one")
        if self.discretisation.density == "summation":
            if self.discretisation.frame != "lagrangian":
                raise ValueError("discretisation.density 'summation' takes ρ from moving particles' positions: it "
                                 "needs frame = lagrangian (fixed particles would keep their start density)")
            if self.free_surface is not None:
                raise ValueError("discretisation.density 'summation' reads a free surface's cut kernel support as "
                                 "expansion: leave it out with free_surface")
            if any(part.pressure != 0.0 or part.hydrostatic for part in self.geometry.fluid):
                raise ValueError("discretisation.density 'summation' gives each particle ρ = (m_i/ΔV_i⁰) Σ_j W_ij "
                                 "ΔV_j⁰: a start pressure would stay with every particle as a fixed offset wherever "
                                 "it moves (a Taylor–Green vortex's max |v| then ends 52 % off): leave the fluid's "
                                 "pressure and hydrostatic out, or keep the continuity density")
            dropped = {"stabilisers.delta_sph": self.stabilisers.delta_sph,
                       "stabilisers.density_reinitialisation": self.stabilisers.density_reinitialisation}
            for name, value in dropped.items():
                if value is not None:
                    raise ValueError(f"{name} changes Dρ/Dt or ρ, which discretisation.density 'summation' "
                                     "replaces every step: leave one of them out")
        if self.discretisation.continuity == "kernel":
            if self.discretisation.method == "sph":
                raise ValueError("discretisation.continuity 'kernel' is SPH's own continuity equation already: it "
                                 "applies to method 'fpm' or 'cspm'")
            if self.discretisation.frame != "lagrangian":
                raise ValueError("discretisation.continuity 'kernel' follows how moving particles pack: it needs "
                                 "frame = lagrangian")
            if self.discretisation.density == "summation":
                raise ValueError("discretisation.continuity 'kernel' has no continuity equation to change with "
                                 "discretisation.density 'summation'")
        shifting = self.stabilisers.particle_shifting
        if shifting is not None and shifting.surface != "interior" and self.free_surface is None:
            raise ValueError("stabilisers.particle_shifting.surface 'tangential' treats the free surface: it needs "
                             "free_surface")
        if self.discretisation.sph_pressure != "difference" and self.discretisation.method != "sph":
            raise ValueError("discretisation.sph_pressure applies to method 'sph' only")
        if self.free_surface is not None and self.free_surface.condition == "implicit" and \
                self.discretisation.sph_pressure != "symmetric":
            raise ValueError("free_surface.condition 'implicit' relies on the symmetric SPH pressure term "
                             "(discretisation.sph_pressure = 'symmetric'); the difference form needs 'imposed'")
        if self.free_surface is not None and self.free_surface.connected_air and any(self.geometry.periodic):
            raise ValueError("free_surface.connected_air floods the air from the particles' bounding box, "
                             "which a periodic axis has no outside of")
        if "free_surface" in self.output.fields and self.free_surface is None:
            raise ValueError("output field 'free_surface' needs free_surface to be set")
        delta = self.stabilisers.delta_sph
        if delta is not None and delta.correction == "antuono" and self.discretisation.method == "sph":
            raise ValueError("delta_sph.correction 'antuono' needs a renormalised density gradient: method 'fpm' or "
                             "'cspm' (or correction 'fourtakas')")
        if self.stabilisers.stable_self_coupling and self.discretisation.sph_pressure == "symmetric":
            raise ValueError("stabilisers.stable_self_coupling reverses the difference-form pressure gradient's "
                             "self-coupling; the symmetric SPH pressure term has none to reverse")
        if self.discretisation.viscous_blend > 0.0 and self.fluid.nu == 0.0:
            raise ValueError("discretisation.viscous_blend blends a viscous term: it needs ν > 0")
        return self

    def to_json(self) -> str:
        return json.dumps(self.model_dump(mode="json"), indent=2)
