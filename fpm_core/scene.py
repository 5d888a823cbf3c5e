"""From a case spec to particles: positions, volumes, smoothing lengths and kinds.

Fluid particles come first (indices 0..fluid_count−1), then the fixed virtual wall particles.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .expressions import evaluate
from .kernels import SUPPORT
from .spec import CaseSpec, FluidBlock, FluidDisc, FluidPolygon, MeshFluid, WallCircle, WallPolyline, WallSegment

FLUID, WALL, MOVING_WALL = 0, 1, 2
"""Values of the ``kind`` field."""


@dataclass(frozen=True)
class Scene:
    x: np.ndarray  # (N, 2) m
    v: np.ndarray  # (N, 2) m/s; walls keep theirs (prescribed)
    volume: np.ndarray  # (N,) m², initial lumped volumes
    h: np.ndarray  # (N,) m
    kind: np.ndarray  # (N,) int8
    fluid_count: int
    spacing: float  # nominal fluid particle spacing dx, m
    bounds: np.ndarray  # (2, 2) [[xlo, xhi], [ylo, yhi]]: a fluid particle outside has left the domain
    depth: np.ndarray  # (fluid_count,) m below the surface of a hydrostatic part, along F (0 elsewhere)
    pressure: np.ndarray  # (fluid_count,) Pa, initial pressure above p(ρ0) (the parts' ``pressure``)
    wall_tangent: np.ndarray  # (N − fluid_count, 2) unit vector along each wall particle's wall
    free_slip: np.ndarray  # (N − fluid_count,) bool: the wall's slip is "free_slip"
    extrapolated_no_slip: np.ndarray  # (N − fluid_count,) bool: the wall's slip is "no_slip_extrapolated"

    @property
    def count(self) -> int:
        return self.x.shape[0]


def block_particles(block: FluidBlock) -> tuple[np.ndarray, np.ndarray]:
    """Particles at the cell centres of the block's grid, volume dx²."""
    (x0, y0), (lx, ly), (nx, ny) = block.origin, block.size, block.counts
    dx = lx / nx
    gx = x0 + (np.arange(nx) + 0.5) * dx
    gy = y0 + (np.arange(ny) + 0.5) * (ly / ny)
    x = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    if block.jitter:
        x += np.random.default_rng(block.seed).uniform(-block.jitter, block.jitter, x.shape) * dx
    return x, np.full(len(x), dx * (ly / ny))


def _lattice(lo: np.ndarray, hi: np.ndarray, spacing: float) -> np.ndarray:
    """Points lo + (i + ½, j + ½)·spacing of the square lattice that fall in the box [lo, hi]."""
    counts = np.maximum(1, np.floor((hi - lo) / spacing + 1e-9).astype(int))
    axes = [lo[a] + (np.arange(counts[a]) + 0.5) * spacing for a in range(2)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)


def disc_particles(disc: FluidDisc) -> tuple[np.ndarray, np.ndarray]:
    """Lattice points (centred on the disc) with inner_radius ≤ |x − centre| < radius, volume spacing²."""
    centre, dx = np.asarray(disc.centre), disc.spacing
    half = math.ceil(disc.radius / dx)  # lattice from centre − half·dx: symmetric about the centre
    x = _lattice(centre - half * dx, centre + half * dx, dx)
    r2 = np.sum((x - centre) ** 2, axis=1)
    x = x[(r2 < disc.radius**2) & (r2 >= disc.inner_radius**2)]
    return x, np.full(len(x), dx * dx)


def inside_polygon(x: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Even–odd rule: True where a ray from x along +x crosses the polygon's edges an odd number of times."""
    inside = np.zeros(len(x), dtype=bool)
    px, py = x[:, 0], x[:, 1]
    for (ax, ay), (bx, by) in zip(vertices, np.roll(vertices, -1, axis=0)):
        straddles = (ay > py) != (by > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            cross_x = ax + (py - ay) * (bx - ax) / (by - ay)
        inside ^= straddles & (px < cross_x)
    return inside


def polygon_particles(polygon: FluidPolygon) -> tuple[np.ndarray, np.ndarray]:
    """Lattice points (from the bounding box's lower left corner) inside the polygon, volume spacing²."""
    vertices, dx = np.asarray(polygon.vertices, dtype=float), polygon.spacing
    x = _lattice(vertices.min(axis=0), vertices.max(axis=0), dx)
    x = x[inside_polygon(x, vertices)]
    if not len(x):
        raise ValueError(f"the polygon holds no lattice point at spacing {dx:g} m (too thin?)")
    return x, np.full(len(x), dx * dx)


def _read_mesh(path: str):
    import meshio

    try:
        return meshio.read(path)
    except Exception as exc:  # meshio raises many types for unreadable files
        raise ValueError(f"cannot read mesh {path!r}: {exc}") from exc


def surface_height(part, up: np.ndarray) -> float:
    """The highest point of a fluid part along the unit vector ``up`` (m): the free surface of a hydrostatic part."""
    if isinstance(part, FluidBlock):
        (x0, y0), (w, h) = part.origin, part.size
        corners = np.array([[x0, y0], [x0 + w, y0], [x0, y0 + h], [x0 + w, y0 + h]])
    elif isinstance(part, FluidPolygon):
        corners = np.asarray(part.vertices, dtype=float)
    elif isinstance(part, FluidDisc):
        return float(np.dot(part.centre, up) + part.radius)
    else:
        corners = _read_mesh(part.path).points[:, :2]
    return float((corners @ up).max())


def mesh_particles(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Section 2.1: one particle at each cell centroid of a 2D triangle/quad mesh, volume = cell area."""
    mesh = _read_mesh(path)
    centres, areas = [], []
    for block in mesh.cells:
        if block.type not in ("triangle", "quad"):
            continue
        poly = mesh.points[block.data][:, :, :2]  # (cells, corners, 2)
        xs, ys = poly[..., 0], poly[..., 1]
        xn, yn = np.roll(xs, -1, axis=1), np.roll(ys, -1, axis=1)
        cross = xs * yn - xn * ys
        area = 0.5 * cross.sum(axis=1)
        cx = ((xs + xn) * cross).sum(axis=1) / (6.0 * area)
        cy = ((ys + yn) * cross).sum(axis=1) / (6.0 * area)
        centres.append(np.column_stack([cx, cy]))
        areas.append(np.abs(area))
    if not centres:
        raise ValueError(f"mesh {path!r} has no triangle or quad cells")
    area = np.concatenate(areas)
    if np.any(area <= 0):
        raise ValueError(f"mesh {path!r} has degenerate (zero-area) cells")
    return np.concatenate(centres), area


def fluid_particles(part) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 2) m and volumes (N,) m² of one fluid part."""
    if isinstance(part, FluidBlock):
        return block_particles(part)
    if isinstance(part, FluidDisc):
        return disc_particles(part)
    if isinstance(part, FluidPolygon):
        return polygon_particles(part)
    return mesh_particles(part.path)


def wall_velocities(wall, x: np.ndarray) -> np.ndarray:
    """The prescribed velocity (m/s) of wall particles x: a segment's or polyline's sliding velocity, or a
    circle's ω × (x − centre)."""
    if isinstance(wall, WallCircle):
        r = x - np.asarray(wall.centre)
        return wall.angular_velocity * np.column_stack([-r[:, 1], r[:, 0]])
    return np.broadcast_to(np.asarray(wall.velocity, dtype=float), x.shape).copy()


def circle_wall_particles(wall: WallCircle) -> tuple[np.ndarray, np.ndarray, float]:
    """``count`` particles at the centres of equal sub-arcs; spacing = the arc length between them."""
    step = (wall.end_angle - wall.start_angle) / wall.count
    theta = wall.start_angle + (np.arange(wall.count) + 0.5) * step
    x = np.asarray(wall.centre) + wall.radius * np.column_stack([np.cos(theta), np.sin(theta)])
    spacing = wall.radius * step
    vol = wall.volume if wall.volume is not None else spacing * spacing
    return x, np.full(wall.count, vol), spacing


def polyline_wall_particles(wall: WallPolyline) -> tuple[np.ndarray, np.ndarray, float]:
    """Particles at every vertex and evenly between them (WallPolyline); volume = spacing² by default."""
    pts = np.asarray(wall.points + (wall.points[:1] if wall.closed else []), dtype=float)
    pieces = [a + (np.arange(n) / n)[:, None] * (b - a) for a, b, n in zip(pts[:-1], pts[1:], wall.piece_counts())]
    if not wall.closed:
        pieces.append(pts[-1:])
    x = np.concatenate(pieces)
    vol = wall.volume if wall.volume is not None else wall.spacing**2
    return x, np.full(len(x), vol), wall.spacing


def wall_particles(wall) -> tuple[np.ndarray, np.ndarray, float]:
    """Positions, volumes and spacing of one wall (segment, circle or polyline)."""
    if isinstance(wall, WallCircle):
        return circle_wall_particles(wall)
    if isinstance(wall, WallPolyline):
        return polyline_wall_particles(wall)
    return segment_wall_particles(wall)


def wall_lines(wall) -> np.ndarray:
    """The wall as straight pieces, (k, 2, 2) [start, end]: a segment itself, a polyline's pieces,
    a circle's chords between the ends of its sub-arcs (the wall-crossing check uses them)."""
    if isinstance(wall, WallCircle):
        theta = wall.start_angle + np.arange(wall.count + 1) * (wall.end_angle - wall.start_angle) / wall.count
        pts = np.asarray(wall.centre) + wall.radius * np.column_stack([np.cos(theta), np.sin(theta)])
    elif isinstance(wall, WallPolyline):
        pts = np.asarray(wall.points + (wall.points[:1] if wall.closed else []), dtype=float)
    else:
        pts = np.asarray([wall.start, wall.end], dtype=float)
    return np.stack([pts[:-1], pts[1:]], axis=1)


def wall_tangents(wall, x: np.ndarray) -> np.ndarray:
    """Unit vectors along the wall at each of its particles x (the free-slip condition uses them)."""
    if isinstance(wall, WallCircle):
        radial = (x - np.asarray(wall.centre)) / wall.radius
        return np.column_stack([-radial[:, 1], radial[:, 0]])
    pieces = wall_lines(wall)
    along = pieces[:, 1] - pieces[:, 0]
    along /= np.linalg.norm(along, axis=1)[:, None]
    if isinstance(wall, WallPolyline):  # a vertex's particle takes the piece that starts there
        counts = wall.piece_counts() + ([] if wall.closed else [1])
        return np.repeat(np.vstack([along, along[-1:]]) if not wall.closed else along, counts, axis=0)
    return np.broadcast_to(along[0], x.shape)


def segment_wall_particles(wall: WallSegment) -> tuple[np.ndarray, np.ndarray, float]:
    start, end = np.asarray(wall.start), np.asarray(wall.end)
    length = float(np.linalg.norm(end - start))
    if wall.include_ends:
        s = np.linspace(0.0, 1.0, wall.count)
        spacing = length / (wall.count - 1)
    else:
        s = (np.arange(wall.count) + 0.5) / wall.count
        spacing = length / wall.count
    x = start + s[:, None] * (end - start)
    vol = wall.volume if wall.volume is not None else spacing * spacing
    return x, np.full(wall.count, vol), spacing


def fluid_count(spec: CaseSpec) -> int:
    """Number of fluid particles, without building them (a mesh file is read for its cells)."""
    total = 0
    for part in spec.geometry.fluid:
        if isinstance(part, FluidBlock):
            total += part.counts[0] * part.counts[1]
        else:
            total += len(fluid_particles(part)[1])
    return total


def nominal_spacing(spec: CaseSpec) -> float:
    """The fluid spacing dx that sets h = h_over_dx · dx: the first part's, or √(mean cell area) of a mesh."""
    first = spec.geometry.fluid[0]
    if not isinstance(first, MeshFluid):
        return first.spacing
    return math.sqrt(float(np.mean(mesh_particles(first.path)[1])))


WALL_SPACING_TOLERANCE = 0.1
"""A wall spacing further than this (relative) from the fluid's warns: the wall's kernel sums,
pressure and force were tuned on a matching lattice."""


def _check_wall_spacing(k: int, wall_dx: float, dx: float, h_over_dx: float) -> None:
    """Warn when wall k's particle spacing differs from the fluid's by more than 10 %; refuse it when a
    fluid particle could pass between two wall particles without either in its kernel support."""
    if wall_dx >= SUPPORT * h_over_dx * dx:
        raise ValueError(f"geometry.walls.{k}: particle spacing {wall_dx:.4g} m is at least the kernel support "
                         f"2h = {SUPPORT * h_over_dx * dx:.4g} m: fluid would pass between the wall particles "
                         f"(fluid spacing {dx:.4g} m)")
    if abs(wall_dx / dx - 1.0) > WALL_SPACING_TOLERANCE:
        warnings.warn(f"geometry.walls.{k}: particle spacing {wall_dx:.4g} m differs from the fluid's {dx:.4g} m "
                      f"by {100.0 * abs(wall_dx / dx - 1.0):.0f} % (more than 10 %): expect a wrong wall pressure "
                      f"and force", stacklevel=3)


def build_scene(spec: CaseSpec) -> Scene:
    xs, vs, vols, depths, pressures = [], [], [], [], []
    force = np.asarray(spec.body_force, dtype=float)
    up = -force / np.linalg.norm(force) if force.any() else np.array([0.0, 1.0])  # against the body force
    for part in spec.geometry.fluid:
        x, vol = fluid_particles(part)
        depths.append(surface_height(part, up) - x @ up if part.hydrostatic else np.zeros(len(x)))
        xs.append(x)
        vols.append(vol)
        vs.append(np.column_stack([evaluate(component, x) for component in part.velocity]))
        pressures.append(evaluate(part.pressure, x))
    n_fluid = sum(len(x) for x in xs)
    kinds = [np.full(n_fluid, FLUID, dtype=np.int8)]
    tangents, slips, mirrored = [np.empty((0, 2))], [np.empty(0, dtype=bool)], [np.empty(0, dtype=bool)]
    dx = nominal_spacing(spec)
    for k, wall in enumerate(spec.geometry.walls):
        x, vol, wall_dx = wall_particles(wall)
        _check_wall_spacing(k, wall_dx, dx, spec.discretisation.h_over_dx)
        tangents.append(wall_tangents(wall, x))
        slips.append(np.full(len(x), wall.slip == "free_slip"))
        mirrored.append(np.full(len(x), wall.slip == "no_slip_extrapolated"))
        xs.append(x)
        vols.append(vol)
        v = wall_velocities(wall, x)
        vs.append(v)
        kinds.append(np.full(len(x), MOVING_WALL if v.any() else WALL, dtype=np.int8))
    x = np.concatenate(xs)
    h_over_dx = spec.discretisation.h_over_dx
    h = np.full(len(x), h_over_dx * dx)
    if isinstance(spec.geometry.fluid[0], MeshFluid) or len(spec.geometry.fluid) > 1:
        fluid_vol = np.concatenate(vols)[:n_fluid]
        h[:n_fluid] = h_over_dx * np.sqrt(fluid_vol)
        h[n_fluid:] = h[:n_fluid].max()
    lo, hi = x.min(axis=0), x.max(axis=0)
    margin = 0.5 * (hi - lo) + 4.0 * h.max()
    bounds = np.column_stack([lo - margin, hi + margin])
    return Scene(
        x=x,
        v=np.concatenate(vs).copy(),
        volume=np.concatenate(vols),
        h=h,
        kind=np.concatenate(kinds),
        fluid_count=n_fluid,
        spacing=dx,
        bounds=bounds,
        depth=np.concatenate(depths),
        pressure=np.concatenate(pressures),
        wall_tangent=np.concatenate(tangents),
        free_slip=np.concatenate(slips),
        extrapolated_no_slip=np.concatenate(mirrored),
    )
