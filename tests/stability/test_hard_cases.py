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


# -- dam break (Section 5.4), preset defaults: FPM 50×50, h = 1.3 dx, δ-SPH 0.1 (Fourtakas), AV α = 0.2 (not with
# the walls), tensile clamp, reversed pressure self-coupling --

DAM_DX = 0.5  # m: H0 = 25 m over 50 particles
TANK_LENGTH = 125.0


def _dam_break(tmp_path, t_star_end=8.0, **updates):
    from fpm_core.solver import RunError

    base = fpm_core.preset("dam_break", t_end=t_star_end * (25.0 / 9.81) ** 0.5,
                           **({"sound_speed_factor": updates.pop("sound_speed_factor")}
                              if "sound_speed_factor" in updates else {}))
    spec = _spec(updates, base)
    try:
        fpm_core.run(spec, tmp_path)
        error = None
    except RunError as err:
        error = err
    return spec, fpm_core.Result.open(tmp_path), error


def _energy(result):
    """Kinetic + potential energy per frame (J per m of depth), fluid particles only."""
    mass = 1000.0 * DAM_DX**2
    out = []
    for i in range(result.n_frames):
        frame = result.frame(i)
        y = frame["position"][frame["kind"] == 0, 1]
        out.append(result.diagnostics["kinetic_energy"][i] + mass * 9.81 * y.sum())
    return np.array(out)


def _inside_tank(frame):
    x = frame["position"][frame["kind"] == 0]
    return x[:, 0].min() > 0.0 and x[:, 0].max() < TANK_LENGTH and x[:, 1].min() > 0.0


def _check_finished(result, max_deviation, energy_growth):
    frame = result.frame(-1)
    assert np.all(np.isfinite(frame["velocity"])) and np.all(np.isfinite(frame["density"]))
    assert all(_inside_tank(result.frame(i)) for i in range(0, result.n_frames, 10)) and _inside_tank(frame)
    assert result.diagnostics["max_density_deviation"].max() < max_deviation
    energy = _energy(result)
    d = result.diagnostics
    print(f"\nt* {d['t_star'][-1]:.2f}: max |rho/rho0 - 1| {d['max_density_deviation'].max():.3f}, max speed "
          f"{d['max_speed'].max():.1f} m/s, energy <= {energy.max() / energy[0]:.4f} E0, {energy[-1] / energy[0]:.3f} left")
    assert energy.max() / energy[0] < 1.0 + energy_growth  # the stabilisers dissipate; nothing is created
    return energy


def _check_stopped(result, error, t_star_range):
    # the solver's diagnosis: step, time, reason and particles, the offending state as the last frame,
    # every earlier frame kept
    lo, hi = t_star_range
    assert lo <= error.t / (25.0 / 9.81) ** 0.5 <= hi, error
    assert result.metadata["status"] == "failed" and str(error) in result.metadata["error"]
    assert result.steps[-1] == error.step and result.n_frames > 10
    assert np.all(np.isfinite(result.frame(-2)["velocity"]))


@pytest.mark.slow
def test_dam_break_past_the_far_wall_impact_to_t_star_8(tmp_path):
    # measured: runs to t* = 8 (the front hits the far wall at t* ≈ 3.3, the overturning wave falls
    # back and reflects off the back wall); max |ρ/ρ0 − 1| 0.136 (at t* = 3.53), max speed 29.9 m/s (t* =
    # 2.51), energy ≤ 1.0032 E0, 26.5 % of it left at the end. Without the reversed pressure self-coupling
    # (issue 11, session 1): 0.264 (t* = 7.24), 49.4 m/s, 22.7 % left; before issue 11 0.178, 44.2 m/s,
    # 15.6 % left (AV between fluid and walls dissipated more). ~50 s on one core.
    _, result, error = _dam_break(tmp_path)
    assert error is None, error
    assert result.diagnostics["t_star"][-1] == pytest.approx(8.0, abs=1e-3)
    energy = _check_finished(result, max_deviation=0.25, energy_growth=0.01)
    assert 0.05 < energy[-1] / energy[0] < 0.3


@pytest.mark.slow
def test_dam_break_from_a_25_percent_perturbed_start(tmp_path):
    # measured (issue 11 defaults, reversed self-coupling): runs to t* = 8; max |ρ/ρ0 − 1| 0.198, max speed
    # 43.2 m/s, energy ≤ 1.0199 E0, 30.5 % left (without the reversed coupling 0.194, 32.7 m/s, ≤ 1.019 E0,
    # 21 %; before issue 11: 0.205, 48.7 m/s, ≤ 1.018 E0). The perturbed start is not in
    # hydrostatic balance: the first steps convert its excess into motion
    _, result, error = _dam_break(tmp_path, **{"geometry.fluid.0.jitter": 0.25})
    assert error is None, error
    _check_finished(result, max_deviation=0.25, energy_growth=0.03)


@pytest.mark.slow
def test_dam_break_stiffer_fluid_c0_20_sqrt_gh(tmp_path):
    # measured (issue 11 defaults, reversed self-coupling): runs to t* = 8; max |ρ/ρ0 − 1| 0.100, max speed
    # 28.2 m/s, energy ≤ 1.0008 E0, 22 % left (without the reversed coupling 0.213, 32.1 m/s, 21 %; before
    # issue 11: 0.141, 42.1 m/s, ≤ 1.0007 E0, 22 %). With h = 1.1 dx and the surface threshold 0.75 it stopped at t* = 6.13: a surface
    # particle at the bed launched by its wall neighbours' extrapolated pressure.
    _, result, error = _dam_break(tmp_path, sound_speed_factor=20.0)
    assert error is None, error
    assert result.diagnostics["t_star"][-1] == pytest.approx(8.0, abs=1e-3)
    _check_finished(result, max_deviation=0.25, energy_growth=0.01)


@pytest.mark.slow
def test_dam_break_time_step_at_0_9_of_the_stability_limit(tmp_path):
    # dt = 0.9 × 0.5 h/c = 1.87e-3 s (1.3× the preset's 0.35 h/c). Measured (issue 11 defaults, reversed
    # self-coupling): runs to t* = 8; max |ρ/ρ0 − 1| 0.109, max speed 31.1 m/s, energy ≤ 1.0032 E0, 28 % left
    # (without the reversed coupling 0.254 and a 89.0 m/s splash particle; before issue 11 0.203, 31.5 m/s,
    # ≤ 1.003 E0, 15 %). With h = 1.1 dx and the
    # surface threshold 0.75 it stopped between t* = 4.4 and 6.6 (chaotic: the time moved with
    # round-off changes).
    from fpm_core.timestep import stable_coefficients, time_step_limits

    spec = fpm_core.preset("dam_break")
    h = spec.discretisation.h_over_dx * DAM_DX
    dt = 0.9 * time_step_limits(spec, h, stable_coefficients(spec)).smallest[1]
    _, result, error = _dam_break(tmp_path, **{"time.dt": dt})
    assert result.metadata["dt"] == pytest.approx(1.87e-3, rel=0.01)
    assert error is None, error
    _check_finished(result, max_deviation=0.25, energy_growth=0.01)


def test_dam_break_without_stabilisers_stops_with_a_diagnosis(tmp_path):
    # measured: stops at t* = 0.865 (step 950): an interior particle of the column, at (5.4, 7.4) m,
    # swings to |ρ/ρ0 − 1| = 0.514, speeds reach 155 m/s; 29 frames kept, the last one the offending
    # state (with h = 1.1 dx: t* = 0.687, two particles at the bed). ~10 s.
    _, result, error = _dam_break(tmp_path, t_star_end=1.0, stabilisers={})
    assert error is not None and "exceeds 0.5" in error.reason
    _check_stopped(result, error, (0.77, 0.96))
