"""Particles clump in a thin layer with FPM's corrected continuity equation (issue 11, docs/method.md
"Clumping in thin layers"): a layer four particles thick sliding along a periodic bed at 20 m/s with a
velocity wave of ±2 m/s over its 20 m, the dam break's physics at its scale (``_free_surface_case``, H0 = 25 m,
dx = 0.5 m, c0 = 10 √(g H0)). The measure is the largest number density Σ_j W_ij ΔV_j⁰
(physics.number_density, 1 on the start lattice).

Measured at t = 2 s (1377 steps): FPM 1.307 (CSPM 1.706) with the method's own ∇·v in Eq. 20a; FPM 1.021
(CSPM 1.022) with ``discretisation.continuity = "kernel"``; SPH, whose continuity equation is that kernel
form, 1.010 (1.016 at most over 4 s). Switching off the tensile clamp, δ-SPH, the reversed self-coupling or
the free surface does not stop the clumping (docs/validation.md), the kernel continuity does.
"""

import numpy as np
import pytest

from fpm_core.physics import number_density
from fpm_core.presets import COURANT_FREE_SURFACE, H_OVER_DX_FREE_SURFACE, _free_surface_case
from fpm_core.scene import build_scene
from fpm_core.solver import FlowSolver
from fpm_core.spec import FluidBlock, WallSegment
from fpm_core.timestep import resolve_time_step

DX, ACROSS, ROWS, SPEED, WAVE = 0.5, 40, 4, 20.0, 2.0
PACKED = 0.03
"""Twice SPH's largest rise in this scene (1.6 % over 4 s): the clumping issue 11 measured is 27–57 %."""


def _sliding_layer(method, continuity):
    length = ACROSS * DX
    bed = [WallSegment(start=(0.0, -(r + 0.5) * DX), end=(length, -(r + 0.5) * DX), count=ACROSS) for r in range(3)]
    layer = FluidBlock(origin=(0.0, 0.0), size=(length, ROWS * DX), counts=(ACROSS, ROWS), hydrostatic=True,
                       velocity=(f"{SPEED} + {WAVE}*sin(2*pi*x/{length})", "0"))
    spec = _free_surface_case("sliding_layer", method=method, fluid=[layer], walls=bed, dx=DX, depth=25.0,
                              h_over_dx=H_OVER_DX_FREE_SURFACE, courant=COURANT_FREE_SURFACE, sound_speed_factor=10.0,
                              t_end=2.0, measures=[], output_interval=1.0)
    return spec.model_copy(update={
        "geometry": spec.geometry.model_copy(update={"periodic": ((0.0, length), None)}),
        "discretisation": spec.discretisation.model_copy(update={"continuity": continuity})})


def _largest_number_density(method, continuity):
    spec = _sliding_layer(method, continuity)
    scene = build_scene(spec)
    solver = FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
    while solver.t < spec.time.t_end:
        solver.step()
        solver.check()
        solver.check_walls()
    nf = solver.nf
    solver._neighbours(solver.x)
    n = np.empty(nf)
    number_density(solver.x, solver.box.length, solver.start, solver.index, scene.volume, solver.h, solver.kernel,
                   np.zeros(nf, dtype=bool), nf, n)
    return float(n.max())


@pytest.mark.parametrize("method", ["fpm", "cspm"])
def test_a_thin_layer_clumps_with_the_corrected_continuity_equation(method):
    assert _largest_number_density(method, "method") > 1.2  # measured 1.307 (FPM), 1.706 (CSPM)


@pytest.mark.parametrize("method,continuity", [("fpm", "kernel"), ("cspm", "kernel"), ("sph", "method")])
def test_the_kernel_continuity_keeps_a_thin_layer_packed_as_sph_does(method, continuity):
    assert _largest_number_density(method, continuity) < 1.0 + PACKED  # measured 1.021 / 1.022 / 1.010
