"""Water at rest stays at rest under every combination of options a spec accepts.

Scenes built by hand (no preset): a periodic channel between wall rows, a periodic box, an annulus between
circle walls, all at rest with no body force. Method, kernel, h, frame, EOS, SPH pressure form, viscosity and
its blend, stabilisers, wall slip, wall force, transport velocity and summation density are drawn at random
(fixed seed); a draw the spec refuses is skipped, one the solver refuses at its start must name the
option. Every run must end with the fluid at rest to round-off. Random draws of this kind found the
symmetric SPH term pushing fluid into single wall rows with the linear EOS's background pressure (stopped in 19 steps) and the transport
velocity driving a channel at rest to 1.2 m/s within 0.02 s.
"""

import math
import random

import pydantic
import pytest

import fpm_core
from fpm_core.spec import CaseSpec

DRAWS = 24
AT_REST = 1e-9  # m/s: round-off of c = 22 m/s over 30 steps is ~1e-14


def _channel(rng, dx=0.05):
    width = 10 * dx
    walls = [{"kind": "segment", "start": [0.0, y], "end": [width, y], "count": 10,
              "slip": rng.choice(["no_slip", "free_slip", "no_slip_extrapolated"])} for y in (0.0, width)]
    return {"fluid": [{"origin": [0.0, 0.0], "size": [width, width], "counts": [10, 10]}], "walls": walls,
            "periodic": [[0.0, width], None]}


def _box(rng):
    return {"fluid": [{"origin": [0.0, 0.0], "size": [1.0, 1.0], "counts": [12, 12]}],
            "periodic": [[0.0, 1.0], [0.0, 1.0]]}


def _annulus(rng, dx=0.05):
    inner, outer = 0.25, 0.75
    return {"fluid": [{"kind": "disc", "centre": [0.0, 0.0], "radius": outer - 0.5 * dx,
                       "inner_radius": inner + 0.5 * dx, "spacing": dx}],
            "walls": [{"kind": "circle", "centre": [0.0, 0.0], "radius": r, "count": round(2 * math.pi * r / dx),
                       "slip": rng.choice(["no_slip", "free_slip"])} for r in (inner, outer)]}


def _draw(rng) -> dict:
    geometry = rng.choice([_channel, _box, _annulus])(rng)
    nu = rng.choice([0.0, 1e-3])
    method = rng.choice(["fpm", "cspm", "sph"])
    frame = rng.choice(["lagrangian", "lagrangian", "eulerian"])
    disc = {"method": method, "kernel": rng.choice(["cubic_spline", "wendland_c2"]),
            "h_over_dx": rng.choice([1.1, 1.3]), "frame": frame}
    if nu > 0.0:
        disc["viscous_blend"] = rng.choice([0.0, 0.5, 1.0])
    if method == "sph":
        disc["sph_pressure"] = rng.choice(["difference", "symmetric"])
    if frame == "eulerian":
        disc["upwinding"] = rng.choice([0.0, 2.0])
        disc["wall_density"] = rng.choice(["rest", "extrapolated"])
    stabilisers = {"tensile_clamp": rng.random() < 0.5,
                   "stable_self_coupling": rng.random() < 0.3 and disc.get("sph_pressure") != "symmetric"}
    if rng.random() < 0.5:
        stabilisers["delta_sph"] = {"delta": 0.1, "correction": rng.choice(["fourtakas", "none"])}
    if rng.random() < 0.5:
        stabilisers["artificial_viscosity"] = {"alpha": 0.1, "wall_alpha": rng.choice([0.0, 0.1])}
    if rng.random() < 0.3:
        stabilisers["density_reinitialisation"] = {"every": 10}
    if frame == "lagrangian" and rng.random() < 0.4:
        disc["transport_velocity"] = {}
    elif frame == "lagrangian" and rng.random() < 0.3:
        stabilisers["particle_shifting"] = {"strength": 2.0}
    tree = {"geometry": geometry, "fluid": {"rho0": 1000.0, "nu": nu},
            "eos": {"kind": rng.choice(["tait", "linear"]), "sound_speed": 22.0}, "body_force": [0.0, 0.0],
            "stabilisers": stabilisers, "discretisation": disc, "time": {"t_end": 0.02, "dt": "auto"},
            "output": {"every": 10, "fields": ["density"], "vtu": False, "checkpoint": None}}
    if frame == "lagrangian" and geometry.get("walls") and rng.random() < 0.4:
        tree["wall_force"] = {"strength": 5.0, "cutoff": 0.025}
    if frame == "lagrangian" and not ({"delta_sph", "density_reinitialisation"} & set(stabilisers)) and \
            rng.random() < 0.5:
        disc["density"] = "summation"
    return tree


def _accepted_draws():
    rng = random.Random(2026)
    draws = []
    while len(draws) < DRAWS:
        tree = _draw(rng)
        try:
            draws.append(CaseSpec.model_validate(tree))
        except pydantic.ValidationError:
            continue
    return draws


@pytest.mark.parametrize("spec", _accepted_draws(), ids=lambda s: f"{s.discretisation.method}-{s.discretisation.frame}")
def test_water_at_rest_stays_at_rest(spec, tmp_path):
    try:
        result = fpm_core.run(spec, tmp_path)
    except ValueError as err:  # refused at the start (wall force, transport velocity or summed density by thin walls)
        assert any(option in str(err) for option in ("wall_force", "transport_velocity", "density")), err
        return
    assert float(result.diagnostics["max_speed"].max()) < AT_REST
