"""The bulk viscosity (spec.stabilisers.bulk_viscosity, physics.bulk_viscosity) against linear acoustics.

A standing sound wave u = A sin(kx) in a periodic box: with Dv/Dt = −∇p/ρ + ν∇²v + (ζ/ρ)∇(∇·v) its energy
(kinetic plus c²δρ²/2ρ0) decays as exp(−(ν + ζ/ρ) k² t) (Landau & Lifshitz, Fluid Mechanics §79, with our
viscous term μ∇²v in place of the full compressible stress). The scheme's own damping at 20 particles a
wavelength is measured in the same run without ζ, so the test compares the extra decay exp(−(ζ/ρ) k² t).
"""

import math

import numpy as np
import pytest

from fpm_core.scene import build_scene
from fpm_core.solver import FlowSolver
from fpm_core.spec import CaseSpec

C, NU, AMPLITUDE = 1.0, 1e-3, 1e-3  # m/s, m²/s, m/s (Mach 1e-3: linear)
K = 2.0 * math.pi  # the box is 1 m: one wavelength


def _sound_energy_ratio(bulk: float, t_end: float, n: int) -> float:
    """E(t_end)/E(0) of the wave on n × n particles."""
    spec = CaseSpec.model_validate({
        "geometry": {"fluid": [{"origin": [0.0, 0.0], "size": [1.0, 1.0], "counts": [n, n],
                                "velocity": [f"{AMPLITUDE}*sin(2*pi*x)", "0"]}],
                     "periodic": [[0.0, 1.0], [0.0, 1.0]]},
        "fluid": {"rho0": 1000.0, "nu": NU}, "eos": {"kind": "linear", "sound_speed": C}, "body_force": [0.0, 0.0],
        "discretisation": {"h_over_dx": 1.3, "viscous_blend": 1.0},
        "stabilisers": {"bulk_viscosity": bulk},
        "time": {"t_end": t_end, "dt": 0.2 * 1.3 / n / C}, "output": {"every": 1000, "fields": [], "vtu": False}})
    solver = FlowSolver(spec, build_scene(spec), spec.time.dt)

    def energy():
        rho, v = solver.predicted()
        nf = solver.nf
        return float(np.sum(solver.mass * (0.5 * (v[:nf] ** 2).sum(axis=1)
                                           + 0.5 * C**2 * (rho[:nf] / 1000.0 - 1.0) ** 2)))

    start = energy()
    for _ in range(round(t_end / spec.time.dt)):
        solver.step()
    return energy() / start


def _effective_bulk_viscosity(bulk: float, n: int, t_end: float = 2.0) -> float:
    """ζ/ρ as the decay measures it: −ln(E_ζ/E_0)/(k² t), E_0 the same run without ζ."""
    plain = _sound_energy_ratio(0.0, t_end, n)
    assert plain == pytest.approx(math.exp(-NU * K**2 * t_end), rel=0.05)  # the scheme's own damping is small
    return -math.log(_sound_energy_ratio(bulk, t_end, n) / plain) / (K**2 * t_end)


def test_bulk_viscosity_damps_a_sound_wave_at_the_rate_of_linear_acoustics():
    """ζ/ρ = 0.02 m²/s over 2 periods, 20 particles a wavelength: the decay measures ζ/ρ 6.8 % low (the nested
    first derivatives' error on sin(kx); 1.8 % at 40, second order); bound 10 %."""
    assert _effective_bulk_viscosity(0.02, 20) == pytest.approx(0.02, rel=0.10)


@pytest.mark.slow
def test_bulk_viscosity_converges_to_linear_acoustics():
    """The same at 40 particles a wavelength: measured 1.8 % low (6.8 % at 20); bound 3 %."""
    assert _effective_bulk_viscosity(0.02, 40) == pytest.approx(0.02, rel=0.03)
