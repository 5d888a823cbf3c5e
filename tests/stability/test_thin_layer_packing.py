"""Particles clump in a thin layer with FPM's corrected continuity equation (issue 11, docs/method.md
"Clumping in thin layers"): ``validation.sliding_layer``, a layer four particles thick sliding along a
periodic bed at 20 m/s with a velocity wave of ±2 m/s over its 20 m, the dam break's physics at its scale
(H0 = 25 m, dx = 0.5 m, c0 = 10 √(g H0)). The measure is the largest number density Σ_j W_ij ΔV_j⁰
(physics.number_density, 1 on the start lattice).

Measured at t = 2 s (1377 steps): FPM 1.31 (CSPM 1.706) with the method's own ∇·v in Eq. 20a; FPM 1.021
(CSPM 1.022) with ``discretisation.continuity = "kernel"``; SPH, whose continuity equation is that kernel
form, 1.010 (1.016 at most over 4 s). Switching off the tensile clamp, δ-SPH, the reversed self-coupling or
the free surface does not stop the clumping (docs/validation.md), the kernel continuity does.
"""

import pytest

from fpm_core.scene import build_scene
from fpm_core.solver import FlowSolver
from fpm_core.timestep import resolve_time_step
from fpm_core.validation import largest_number_density, sliding_layer

PACKED = 0.03
"""Twice SPH's largest rise in this scene (1.6 % over 4 s): the clumping issue 11 measured is 27–57 %."""


def _largest_number_density(method, continuity):
    spec = sliding_layer(method, continuity)
    scene = build_scene(spec)
    solver = FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
    while solver.t < spec.time.t_end:
        solver.step()
        solver.check()
        solver.check_walls()
    return largest_number_density(solver)


@pytest.mark.parametrize("method", ["fpm", "cspm"])
def test_a_thin_layer_clumps_with_the_corrected_continuity_equation(method):
    assert _largest_number_density(method, "method") > 1.2  # measured 1.307 (FPM), 1.706 (CSPM)


@pytest.mark.parametrize("method,continuity", [("fpm", "kernel"), ("cspm", "kernel"), ("sph", "method")])
def test_the_kernel_continuity_keeps_a_thin_layer_packed_as_sph_does(method, continuity):
    assert _largest_number_density(method, continuity) < 1.0 + PACKED  # measured 1.021 / 1.022 / 1.010
