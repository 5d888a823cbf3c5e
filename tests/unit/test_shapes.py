"""Fluid discs and polygons on the lattice, and walls along circles and polylines (fpm_core.scene)."""

import math

import numpy as np
import pytest
from pydantic import ValidationError

from fpm_core.scene import disc_particles, inside_polygon, polygon_particles, wall_particles
from fpm_core.spec import FluidDisc, FluidPolygon, Geometry, WallCircle, WallPolyline, WallSegment


def test_disc_is_the_lattice_inside_the_circle_and_symmetric():
    disc = FluidDisc(centre=(0.3, -0.2), radius=1.0, spacing=0.025)
    x, vol = disc_particles(disc)
    r = np.hypot(x[:, 0] - 0.3, x[:, 1] + 0.2)
    assert r.max() < 1.0
    # area within one lattice cell per unit perimeter of πR²
    assert len(x) * 0.025**2 == pytest.approx(math.pi, rel=2 * 0.025 / 1.0)
    assert np.all(vol == 0.025**2)
    # symmetric: every point has its mirror images through the centre lines
    rel = np.round((x - [0.3, -0.2]) / 0.025, 6)
    points = {tuple(p) for p in rel}
    assert all((-a, b) in points and (a, -b) in points for a, b in points)
    # on the lattice centre + (i + ½, j + ½) dx
    np.testing.assert_allclose(rel - 0.5 - np.round(rel - 0.5), 0.0, atol=1e-6)


def test_polygon_square_matches_a_block_and_triangle_keeps_its_half():
    square = FluidPolygon(vertices=[(0, 0), (1, 0), (1, 1), (0, 1)], spacing=0.1)
    x, _ = polygon_particles(square)
    assert len(x) == 100
    tri = FluidPolygon(vertices=[(0, 0), (1, 0), (0, 1)], spacing=0.1)
    xt, _ = polygon_particles(tri)
    assert np.all(xt.sum(axis=1) < 1.0)
    assert len(xt) == 45  # cell centres (i+½, j+½)/10 with i + j + 1 < 10


def test_inside_polygon_even_odd_with_a_concave_shape():
    l_shape = np.array([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)], float)
    pts = np.array([(0.5, 0.5), (1.5, 0.5), (0.5, 1.5), (1.5, 1.5), (3, 0.5), (-0.1, 1)])
    assert inside_polygon(pts, l_shape).tolist() == [True, True, True, False, False, False]


def test_circle_wall_particles_lie_on_the_circle_evenly():
    wall = WallCircle(centre=(1.0, 2.0), radius=0.5, count=40)
    x, vol, spacing = wall_particles(wall)
    np.testing.assert_allclose(np.hypot(x[:, 0] - 1, x[:, 1] - 2), 0.5)
    gaps = np.linalg.norm(np.diff(np.vstack([x, x[:1]]), axis=0), axis=1)
    np.testing.assert_allclose(gaps, gaps[0])
    assert spacing == pytest.approx(2 * math.pi * 0.5 / 40)
    assert vol[0] == pytest.approx(spacing**2)


def test_arc_stays_inside_its_angles():
    wall = WallCircle(centre=(0, 0), radius=1.0, count=10, start_angle=math.pi, end_angle=2 * math.pi)
    x, _, _ = wall_particles(wall)
    assert np.all(x[:, 1] < 0)
    with pytest.raises(ValidationError):
        WallCircle(centre=(0, 0), radius=1.0, count=10, start_angle=1.0, end_angle=0.5)


def test_polyline_walls_line_the_corners():
    tank = WallPolyline(points=[(0, 1), (0, 0), (2, 0), (2, 1)], spacing=0.1)
    x, vol, spacing = wall_particles(tank)
    assert len(x) == tank.count == 10 + 20 + 10 + 1
    for corner in [(0, 0), (2, 0), (0, 1), (2, 1)]:
        assert np.min(np.linalg.norm(x - corner, axis=1)) < 1e-12
    gaps = np.linalg.norm(np.diff(x, axis=0), axis=1)
    np.testing.assert_allclose(gaps, 0.1)
    closed = WallPolyline(points=[(0, 0), (1, 0), (1, 1), (0, 1)], spacing=0.25, closed=True)
    assert wall_particles(closed)[0].shape == (16, 2)


def test_walls_are_told_apart_by_kind_and_segments_need_none():
    geo = Geometry.model_validate({
        "fluid": [{"kind": "disc", "centre": [0, 0], "radius": 1, "spacing": 0.1}],
        "walls": [{"start": [0, 0], "end": [1, 0], "count": 4},
                  {"kind": "circle", "centre": [0, 0], "radius": 1.2, "count": 50},
                  {"kind": "polyline", "points": [[0, 0], [1, 1]], "spacing": 0.1}],
    })
    assert [type(w) for w in geo.walls] == [WallSegment, WallCircle, WallPolyline]


@pytest.mark.parametrize("make", [
    lambda: FluidDisc(centre=(0, 0), radius=0.01, spacing=0.1),
    lambda: FluidDisc(centre=(0, 0), radius=1.0, spacing=9e-4),  # 4.9e6 lattice points: over the limit
    lambda: FluidPolygon(vertices=[(0, 0), (1, 0), (2, 0)], spacing=0.1),
    lambda: WallPolyline(points=[(0, 0), (0, 0)], spacing=0.1),
    lambda: WallPolyline(points=[(0, 0), (1, 0)], spacing=0.1, closed=True),
    lambda: FluidDisc(centre=(0, 0), radius=1.0, spacing=0.1, colour="red"),
])
def test_degenerate_shapes_are_refused(make):
    with pytest.raises(ValidationError):
        make()


def test_a_polygon_without_lattice_points_is_refused():
    sliver = FluidPolygon(vertices=[(0.0, 0.0), (10.0, 0.0), (10.0, 0.012)], spacing=0.1)
    with pytest.raises(ValueError, match="no lattice point"):
        polygon_particles(sliver)


def _scene_of(part, body_force=(0.0, -9.81)):
    from fpm_core.presets import preset
    from fpm_core.scene import build_scene

    base = preset("elliptical_drop")
    return build_scene(base.model_copy(update={"geometry": Geometry(fluid=[part]), "body_force": body_force}))


def test_a_hydrostatic_polygon_and_disc_measure_depth_from_their_highest_point():
    """A sloping-bed tank (a trapezoid) and a disc: depth below the highest vertex / the rim."""
    trapezoid = FluidPolygon(vertices=[(0, 0), (2, 0.5), (2, 1), (0, 1)], spacing=0.05, hydrostatic=True)
    scene = _scene_of(trapezoid)
    np.testing.assert_allclose(scene.depth, 1.0 - scene.x[:, 1], atol=1e-12)
    disc = FluidDisc(centre=(0.0, 2.0), radius=0.5, spacing=0.05, hydrostatic=True)
    scene = _scene_of(disc)
    np.testing.assert_allclose(scene.depth, 2.5 - scene.x[:, 1], atol=1e-12)


def test_hydrostatic_depth_is_taken_along_the_body_force():
    """Gravity along −x (a tank on its side): the surface is the part's largest x."""
    trapezoid = FluidPolygon(vertices=[(0, 0), (2, 0.5), (2, 1), (0, 1)], spacing=0.05, hydrostatic=True)
    scene = _scene_of(trapezoid, body_force=(-9.81, 0.0))
    np.testing.assert_allclose(scene.depth, 2.0 - scene.x[:, 0], atol=1e-12)


def test_a_hydrostatic_part_cannot_also_prescribe_its_pressure():
    with pytest.raises(ValidationError, match="hydrostatic or pressure"):
        FluidDisc(centre=(0.0, 0.0), radius=1.0, spacing=0.1, hydrostatic=True, pressure="1000*x")


def test_a_wall_velocity_may_only_slide_along_the_wall():
    """Wall particles are fixed: a velocity across a wall (a 'piston') would be a silent mass source."""
    WallSegment(start=(0, 0), end=(1, 1), count=10, velocity=(0.1, 0.1))  # along it: a moving plate
    with pytest.raises(ValidationError, match="crosses the wall"):
        WallSegment(start=(0, 0), end=(0, 1), count=10, velocity=(0.1, 0.0))
    with pytest.raises(ValidationError, match=r"crosses the wall \(piece 1\)"):
        WallPolyline(points=[(0, 0), (1, 0), (1, 1)], spacing=0.1, velocity=(1.0, 0.0))


def test_a_turning_circle_wall_moves_along_itself():
    from fpm_core.scene import wall_velocities

    wall = WallCircle(centre=(1.0, 2.0), radius=0.5, count=40, angular_velocity=3.0)
    x, _, _ = wall_particles(wall)
    v = wall_velocities(wall, x)
    r = x - [1.0, 2.0]
    np.testing.assert_allclose(np.einsum("ij,ij->i", v, r), 0.0, atol=1e-12)  # tangential
    np.testing.assert_allclose(np.hypot(*v.T), 3.0 * 0.5)  # ω R
    assert np.all(r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0] > 0)  # anticlockwise


@pytest.mark.parametrize("make", [
    lambda: FluidDisc(centre=(0, 0), radius=1e300, spacing=1e-300),
    lambda: FluidPolygon(vertices=[(0, 0), (1e300, 0), (0, 1e300)], spacing=1e-300),
    lambda: FluidPolygon(vertices=[(0, 0), (1, 0), (0, 1)], spacing=1e300),
], ids=["disc", "polygon-box", "polygon-spacing"])
def test_shapes_whose_sizes_overflow_are_refused_not_crashed(make):
    """Found by the service's schema fuzzing: (2r/dx)**2 raised OverflowError, a 500 at POST /v1/jobs."""
    with pytest.raises(ValidationError):
        make()
