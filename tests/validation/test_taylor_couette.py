"""Taylor–Couette flow between a turning inner cylinder and a fixed outer one, built from the spec by hand:
circle walls (the inner one turning, ``WallCircle.angular_velocity``) around an annulus of fluid, either a
body-fitted polar mesh (``MeshFluid``) or the square lattice cut by the circles (``FluidDisc.inner_radius``).
Reference: the analytic steady profile u_θ(r) = ω R1² (R2²/r − r) / (R2² − R1²) (R1 = 1, R2 = 2, ω = 1,
ν = 1: Re = ω R1 (R2 − R1)/ν = 1). The slowest transient decays as exp(−π² ν t/(R2 − R1)²): at t = 1.5 it
is 4e-7 of U, far below what is measured. Walls: one row of particles on each wall line (the fluid's
boundary), the channels' layout (docs/method.md, Walls).

Measured (Eulerian frame, direct Laplacian, c = 10 U, t = 1.5; ``python -m pytest tests/validation/test_taylor_couette.py -s``):

| fluid | n across the gap | max |u_θ − exact| / U | max |u_r| / U |
|---|---|---|---|
| polar mesh | 10 / 20 | 0.08 % / 0.02 % (order 2) | 0.05 % / 0.01 % |
| lattice cut by the circles | 10 / 20 | 0.72 % / 0.25 % (order 1.5) | 1.2 % / 0.7 % |
| polar mesh, nested viscous term (the paper's scheme, blend 0) | 20 | 2.55 % | 0.17 % |
| walls half a spacing inside the wall lines (a wrong layout) | 20 | 3.8 % (first order) | |
"""

import math

import meshio
import numpy as np
import pytest

from fpm_core.solver import run
from fpm_core.spec import (CaseSpec, Discretisation, Fluid, FluidDisc, Geometry, LinearEOS, MeshFluid, OutputSpec,
                           TimeSpec, WallCircle)

R1, R2, OMEGA, NU = 1.0, 2.0, 1.0, 1.0
U = OMEGA * R1


def exact(r):
    return OMEGA * R1**2 * (R2**2 / r - r) / (R2**2 - R1**2)


def polar_mesh(n: int, path) -> MeshFluid:
    """Quads of the annulus, n across the gap and about square: particles at their centroids."""
    dr = (R2 - R1) / n
    around = round(2.0 * math.pi * 0.5 * (R1 + R2) / dr)
    r, t = np.meshgrid(np.linspace(R1, R2, n + 1), np.linspace(0.0, 2.0 * math.pi, around + 1)[:-1], indexing="ij")
    nodes = np.column_stack([(r * np.cos(t)).ravel(), (r * np.sin(t)).ravel(), np.zeros(r.size)])
    node = np.arange(r.size).reshape(r.shape)
    after = np.roll(node, -1, axis=1)
    quads = np.stack([node[:-1], node[1:], after[1:], after[:-1]], axis=-1).reshape(-1, 4)
    meshio.write(path, meshio.Mesh(nodes, [("quad", quads)]))
    return MeshFluid(path=str(path))


def couette_cell(fluid, n: int, viscous_blend: float = 1.0, t_end: float = 1.5) -> CaseSpec:
    dx = (R2 - R1) / n
    walls = [WallCircle(centre=(0.0, 0.0), radius=R1, count=round(2.0 * math.pi * R1 / dx), angular_velocity=OMEGA),
             WallCircle(centre=(0.0, 0.0), radius=R2, count=round(2.0 * math.pi * R2 / dx))]
    c, h = 10.0 * U, 1.1 * dx
    dt = min(0.25 * h / c, 0.1 * h * h / NU)
    return CaseSpec(name="taylor_couette", geometry=Geometry(fluid=[fluid], walls=walls), fluid=Fluid(rho0=1.0, nu=NU),
                    eos=LinearEOS(sound_speed=c),
                    discretisation=Discretisation(h_over_dx=1.1, frame="eulerian", viscous_blend=viscous_blend),
                    time=TimeSpec(t_end=t_end, dt=dt), output=OutputSpec(every=max(1, round(0.5 / dt)), fields=["kind"]))


def errors(spec: CaseSpec, out_dir) -> tuple[float, float]:
    """Max |u_θ − exact| and max |u_r| over the fluid at the end, in units of U."""
    result = run(spec, out_dir)
    nf = result.metadata["fluid_particles"]
    frame = result.frame(result.n_frames - 1)
    x, v = frame["position"][:nf], frame["velocity"][:nf]
    r = np.hypot(x[:, 0], x[:, 1])
    u_theta = (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0]) / r
    u_r = (x[:, 0] * v[:, 0] + x[:, 1] * v[:, 1]) / r
    return float(np.abs(u_theta - exact(r)).max() / U), float(np.abs(u_r).max() / U)


def test_polar_mesh_10_across_the_gap(tmp_path):
    """Target 0.2 % of U (measured 0.08 %): curved, turning walls are as accurate as the straight channels'."""
    e_theta, e_r = errors(couette_cell(polar_mesh(10, tmp_path / "annulus.vtu"), 10), tmp_path / "run")
    print(f"\npolar mesh, n = 10: u_θ {100 * e_theta:.3f} %, u_r {100 * e_r:.3f} % of U")
    assert e_theta <= 0.002 and e_r <= 0.002


@pytest.mark.slow
def test_polar_mesh_converges_at_second_order(tmp_path):
    coarse, _ = errors(couette_cell(polar_mesh(10, tmp_path / "a10.vtu"), 10), tmp_path / "r10")
    fine, _ = errors(couette_cell(polar_mesh(20, tmp_path / "a20.vtu"), 20), tmp_path / "r20")
    order = math.log2(coarse / fine)
    print(f"\npolar mesh: {100 * coarse:.3f} % → {100 * fine:.3f} %, order {order:.2f}")
    assert fine <= 0.0005 and order >= 1.5


@pytest.mark.slow
def test_a_lattice_cut_by_the_circles_converges(tmp_path):
    """The lattice meets the circles in steps, so the first fluid particle is anywhere from 0 to dx off the wall:
    at least first order (measured 1.5), within 1 % of U at 10 across (measured 0.72 %)."""
    lattice = lambda n: FluidDisc(centre=(0.0, 0.0), radius=R2, inner_radius=R1, spacing=(R2 - R1) / n)
    coarse, _ = errors(couette_cell(lattice(10), 10), tmp_path / "r10")
    fine, _ = errors(couette_cell(lattice(20), 20), tmp_path / "r20")
    print(f"\nlattice: {100 * coarse:.3f} % → {100 * fine:.3f} %, order {math.log2(coarse / fine):.2f}")
    assert coarse <= 0.01 and math.log2(coarse / fine) >= 1.0
