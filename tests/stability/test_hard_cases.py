"""Numerical stability on hard cases: each run ends with finite fields, no particle through a wall
and bounded density and energy — or stops with a diagnosis. Numbers measured are in the asserts'
comments and docs/validation.md."""

import numpy as np
import pytest

import fpm_core
from fpm_core.spec import CaseSpec
from fpm_core.validation import channel_errors


def _spec(tree_update, base):
    tree = base.model_dump(mode="json")
    for dotted, value in tree_update.items():
        node = tree
        *parents, last = dotted.split(".")
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        node[last] = value
    return CaseSpec.model_validate(tree)


def _inside_channel(frame, width):
    fluid = frame["kind"] == 0
    y = frame["position"][fluid, 1]
    return np.all((y > 0.0) & (y < width))


def test_couette_50000_steps_without_drift(tmp_path):
    spec = _spec({"time.t_end": 5.0, "output.every": 10000, "output.vtu": False},
                 fpm_core.preset("couette", re=0.1, resolution=20))
    result = fpm_core.run(spec, tmp_path)
    assert result.metadata["n_steps"] == 50000
    errors = channel_errors(result, spec, times=(1.0, 2.0, 3.0, 4.0, 5.0))
    steady = [e for _, e, _ in errors]
    # measured: the steady error stays at its t = 1 s value to 1e-6 of the plate speed
    assert max(steady) - min(steady) < 1e-5, steady
    assert steady[-1] < 2e-3
    assert result.diagnostics["max_density_deviation"].max() < 1e-3
    for i in range(result.n_frames):
        assert _inside_channel(result.frame(i), 1e-3)


@pytest.mark.parametrize("blend, bounds, density_bound", [
    # the paper's nested term: measured 1500 % of the peak at 0.01 s, 171 % at 0.1 s, 8.7 % at 0.5 s,
    # density deviation 12.6 %: nothing damps the grid-scale noise the kicks leave behind
    (0.0, (20.0, 2.0, 0.10), 0.15),
    # the direct Laplacian damps it: measured 131 % / 15.8 % / 3.4 %, density deviation 3.9 %
    (1.0, (1.6, 0.2, 0.04), 0.05),
])
def test_poiseuille_from_a_disordered_start(blend, bounds, density_bound, tmp_path):
    # ±25 % of dx random displacements: the near-wall particles start inside the LJ cutoff and are kicked
    spec = _spec({"geometry.fluid.0.jitter": 0.25, "output.vtu": False},
                 fpm_core.preset("poiseuille", re=0.025, viscous_blend=blend))
    result = fpm_core.run(spec, tmp_path)
    errors = channel_errors(result, spec)
    frame = result.frame(-1)
    assert np.all(np.isfinite(frame["velocity"])) and _inside_channel(frame, 1e-3)
    for (t, err, _), bound in zip(errors, bounds):
        assert err < bound, (t, errors)  # it recovers, but far from the 0.3 % of the ordered start
    assert result.diagnostics["max_density_deviation"].max() < density_bound


def droplet(radius_particles=8, t_end=0.05):
    """A disc of water (Tait, free surface) at rest with no gravity: it must stay at rest."""
    n = 2 * radius_particles
    dx = 1e-3
    base = {
        "geometry": {"fluid": [{"origin": [0.0, 0.0], "size": [n * dx, n * dx], "counts": [n, n]}]},
        "fluid": {"rho0": 1000.0},
        "eos": {"kind": "tait", "sound_speed": 10.0},
        "free_surface": {},
        "time": {"t_end": t_end},
        "output": {"every": 200, "fields": ["density", "free_surface"], "vtu": False},
    }
    return CaseSpec.model_validate(base)


def test_square_drop_at_rest_stays_at_rest(tmp_path):
    # the corners have one-sided supports (FPM matrix ill-conditioned): fallbacks, never NaN
    result = fpm_core.run(droplet(), tmp_path)
    frame = result.frame(-1)
    assert np.all(np.isfinite(frame["velocity"]))
    assert result.diagnostics["max_speed"].max() < 1e-6  # measured: 0 — p = 0 on the surface, ρ0 inside
    surface = frame["free_surface"].astype(bool)
    x = frame["position"]
    edge = np.isclose(x, x.min(axis=0)).any(axis=1) | np.isclose(x, x.max(axis=0)).any(axis=1)
    # the coverage criterion flags exactly the outer ring of the square (measured)
    np.testing.assert_array_equal(surface, edge)


def test_two_particles_and_one_particle(tmp_path):
    spec = _spec({"geometry.fluid.0.counts": [2, 1], "geometry.fluid.0.size": [2e-3, 1e-3]}, droplet())
    result = fpm_core.run(spec, tmp_path)
    assert np.all(np.isfinite(result.frame(-1)["velocity"]))
    assert result.diagnostics["fallback_count"][-1] == 2
