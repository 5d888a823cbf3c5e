"""Sound speed (Eqs. 27–28) and the explicit time-step limits.

``auto`` takes the usual limits dt ≤ 0.25 h/c, 0.125 h²/ν, 0.25 √(h/|F|). A fixed dt is
refused above the limits this scheme was *measured* to tolerate (``STABLE``): the nested
viscous operator is less stiff than a direct Laplacian, so its limit is wider than 0.125
(see docs/validation.md for the measurement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .physics import sound_speed_estimate
from .spec import CaseSpec, SoundSpeedEstimate

AUTO = {"acoustic": 0.25, "viscous": 0.125, "body_force": 0.25}
STABLE = {"acoustic": 0.5, "viscous": 0.4, "body_force": 0.5}
STABLE_DIRECT_VISCOUS = 0.2
"""The viscous limit with the direct Laplacian alone (viscous_blend = 1): it damps grid-scale
modes, so it is stiffer than the nested operator (measured: stable at 0.2 h²/ν, not at 0.25)."""


def sound_speed(spec: CaseSpec) -> float:
    """c in m/s: given, or from the allowed density variation δ by Eq. 28."""
    c = spec.eos.sound_speed
    if isinstance(c, SoundSpeedEstimate):
        force = math.hypot(*spec.body_force)
        return sound_speed_estimate(c.density_variation, c.velocity_scale, c.length_scale, spec.fluid.nu, force)
    return float(c)


@dataclass(frozen=True)
class TimeStepLimits:
    """The three limits (s) for coefficients ``coeff``; inf where a term is absent."""

    acoustic: float
    viscous: float
    body_force: float

    @property
    def smallest(self) -> tuple[str, float]:
        return min(vars(self).items(), key=lambda kv: kv[1])


def stable_coefficients(spec: CaseSpec) -> dict[str, float]:
    """The measured limits (``STABLE``) for this spec: with a viscous blend b the stiffness is
    (1 − b)·nested + b·direct, so the viscous coefficient is the harmonic blend of the two."""
    blend = spec.discretisation.viscous_blend
    viscous = 1.0 / ((1.0 - blend) / STABLE["viscous"] + blend / STABLE_DIRECT_VISCOUS)
    return {**STABLE, "viscous": viscous}


def time_step_limits(spec: CaseSpec, h: float, coeff=AUTO) -> TimeStepLimits:
    c = sound_speed(spec)
    force = math.hypot(*spec.body_force)
    nu = spec.fluid.nu
    return TimeStepLimits(
        acoustic=coeff["acoustic"] * h / c,
        viscous=coeff["viscous"] * h * h / nu if nu > 0 else math.inf,
        body_force=coeff["body_force"] * math.sqrt(h / force) if force > 0 else math.inf,
    )


def resolve_time_step(spec: CaseSpec, h: float) -> float:
    """The dt to run with; a fixed dt above the measured stability limit raises ValueError."""
    if spec.time.dt == "auto":
        return time_step_limits(spec, h).smallest[1]
    dt = float(spec.time.dt)
    name, limit = time_step_limits(spec, h, stable_coefficients(spec)).smallest
    if dt > limit:
        raise ValueError(
            f"time.dt = {dt:.3g} s exceeds the {name} stability limit {limit:.3g} s "
            f"(h = {h:.3g} m, c = {sound_speed(spec):.3g} m/s, nu = {spec.fluid.nu:.3g} m²/s); "
            f"use a smaller dt or 'auto' ({time_step_limits(spec, h).smallest[1]:.3g} s)"
        )
    return dt
