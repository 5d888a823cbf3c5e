"""The flow solver: Eq. 20 on the particles of a scene, advanced with the leapfrog of Eqs. 22–24.

Only the terms a case declares are assembled: no viscous pass when ν = 0, no wall force
without ``wall_force``, no wall-pressure extrapolation without walls.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numba
import numpy as np

from . import __version__
from .checkpoint import Checkpoint, CheckpointClock, checked_for_resume, checkpoint_path, write_checkpoint
from .kernels import SUPPORT, kernel_id, kernel_value
from .neighbours import Box, _build
from .operators import DEFAULT_MAX_CONDITION, _gradient_weights_2d, _laplacian_weights, method_id
from .output import Result, ResultWriter
from .parallel import chunk_count
from .plan import compile_plan
from .passes import (
    ANTUONO,
    FOURTAKAS,
    NO_CORRECTION,
    _crossed_walls,
    _drift,
    _first_pass,
    _kick,
    _pair_pass,
    _predict,
    _state_ok,
    _viscous_pass,
)
from .physics import (
    FULL_SUPPORT,
    bulk_viscosity,
    connected_air_surface,
    convection,
    direct_viscous,
    free_surface_scan,
    hydrostatic_pressure,
    kernel_continuity,
    number_density,
    particle_shift,
    pressure_linear,
    pressure_tait,
    repulsive_force,
    shepard_density,
    sph_symmetric_pressure_gradient,
    summation_density,
    surface_pressure,
    tensile_clamp,
    transport_velocity,
    upwind_dissipation,
    wall_pressure,
    wall_velocity,
)
from .scene import Scene, build_scene, fluid_count, nominal_spacing, wall_lines
from .spec import CaseSpec, SurgeFront, TaitEOS, WaterHeight
from .timestep import resolve_time_step, sound_speed

MAX_DENSITY_DEVIATION = 0.5
"""|ρ/ρ0 − 1| beyond this stops the run: the weakly compressible model no longer holds."""
SURE_SURFACE = 0.2
"""Coverage below which a particle is on the free surface without the scan (Marrone et al. 2010)."""
PROGRESS_INTERVAL_S = 0.25
SKIN = 0.3
"""Verlet skin in units of h: neighbour lists are reused until a particle has moved SKIN·h/2.

The pairs beyond the support are dropped every step, so a wider skin costs only the distance
test of a few more candidates; in the dam break 0.3 instead of 0.2 makes a third fewer
rebuilds and steps 10 % faster (measured); on a lattice at h = 1.1 dx it adds no pairs."""
MAX_START_KICK = 0.25
"""Spacings the wall force may move a fluid particle in the first time step (a dt²/dx) before the start is
refused: the sloping bed the check was written for has 4.6 and blew up at step 2; the Poiseuille
stability test's ±25 % start, 0.013, recovers."""
PARALLEL_MIN_PARTICLES = 20_000
"""Below this, one thread: launching a parallel region costs more than it saves (measured)."""
_SCRATCH = frozenset({"grad1", "eps", "_density_field", "_shift", "_transport_acc", "_carried", "_support",
                      "_no_surface", "_start_density", "pass_seconds"})
"""Arrays each step fills before it reads them (or never writes), and the pass timer (bench.py): not part
of a checkpoint (a checkpoint written before the timer existed still resumes)."""
_PAIR_ARRAYS = frozenset({"weight", "active", "active_start", "active_end", "grad_weight", "dw_r", "pair_weight",
                          "laplacian_weight", "_chunk_used", "_chunk_start"})
"""The per-pair weights: with moving particles every derivatives call recomputes them (not in a checkpoint)."""
PAIR_CAPACITY_HEADROOM = 1.125
"""The compact pair arrays grow to this times what the active pairs need: reallocated only when they outgrow it."""


@dataclass(frozen=True)
class Progress:
    step: int
    n_steps: int
    t: float
    t_end: float
    wall_s: float
    eta_s: float | None
    frames: int


@dataclass(frozen=True)
class CaseSize:
    particles: int
    steps: int
    frames: int


class RunError(RuntimeError):
    """A run that went wrong numerically: names the step, time, reason and particles."""

    def __init__(self, step: int, t: float, reason: str, particles: np.ndarray):
        self.step, self.t, self.reason = step, t, reason
        self.particles = np.asarray(particles)[:20].tolist()
        shown = ", ".join(map(str, self.particles))
        more = f" (+{len(particles) - 20} more)" if len(particles) > 20 else ""
        super().__init__(f"step {step} (t = {t:.6g} s): {reason}; particles {shown}{more}")


def case_size(spec: CaseSpec) -> CaseSize:
    """Particle, step and frame counts of a case, without running it."""
    n_fluid = fluid_count(spec)
    walls = sum(w.count for w in spec.geometry.walls)
    h = spec.discretisation.h_over_dx * nominal_spacing(spec)
    _check_periodic_length(spec, h)
    dt = resolve_time_step(spec, h)
    steps = _step_count(spec.time.t_end, dt)
    return CaseSize(particles=n_fluid + walls, steps=steps, frames=steps // spec.output.every + 1 +
                    (1 if steps % spec.output.every else 0))


def _check_periodic_length(spec: CaseSpec, h: float) -> None:
    """Refuse a periodic box at most twice the kernel support long: a particle would have two
    images of a neighbour (or its own) inside its support, and the minimum image keeps one."""
    for name, bounds in zip("xy", spec.geometry.periodic):
        if bounds is not None and bounds[1] - bounds[0] <= 2.0 * SUPPORT * h:
            raise ValueError(
                f"geometry.periodic {name}: the length {bounds[1] - bounds[0]:.4g} m must exceed twice the kernel "
                f"support, 2 × {SUPPORT:g} h = {2.0 * SUPPORT * h:.4g} m (h = {h:.4g} m): a particle would see two "
                f"images of its neighbours")


def _step_count(t_end: float, dt: float) -> int:
    return max(1, math.ceil(t_end / dt - 1e-9))


class FlowSolver:
    """State and right-hand side of one case; ``step()`` advances by dt (Eqs. 22–24)."""

    def __init__(self, spec: CaseSpec, scene: Scene, dt: float):
        self.spec, self.scene, self.dt = spec, scene, dt
        nf, n = scene.fluid_count, scene.count
        self.nf = nf
        self.box = Box.from_periodic(list(spec.geometry.periodic), 2)
        self.rho0 = spec.fluid.rho0
        self.c = sound_speed(spec)
        self.mu = spec.fluid.nu * self.rho0
        self.body_force = np.asarray(spec.body_force, dtype=np.float64)
        self.kernel = kernel_id(spec.discretisation.kernel)
        self.method = method_id(spec.discretisation.method)
        self.x = self.box.wrap(scene.x)
        self.v = scene.v.copy()
        self.rho = np.full(n, self.rho0)
        self.p_ref = float(self.pressure(np.array([self.rho0]))[0])
        tait = isinstance(spec.eos, TaitEOS)
        p_start = self.p_ref + hydrostatic_pressure(
            scene.depth, np.hypot(*spec.body_force), self.rho0, self.c, spec.eos.gamma if tait else 1.0, tait)
        # a lattice at rest holds the fluid as compressed as it is (mass ρΔV); a prescribed initial
        # pressure field (a part's ``pressure``) sets ρ only, on the mass of the uncompressed lattice
        self.mass = self.density(p_start) * scene.volume[:nf]
        self.rho[:nf] = self.density(p_start + scene.pressure)
        self.volume = scene.volume.copy()
        self.h = scene.h
        self.p = np.zeros(n)
        self.drho = np.zeros(nf)
        self.dv = np.zeros((nf, 2))
        self.step_index = 0
        self.t = 0.0
        self._half = None  # (rho, v) at t − dt/2 once started
        self._now = (self.rho, self.v)  # ρ and v at t, walls as they are: predicted() forms them in place
        self._stale = True  # _now is to be formed from _half
        self.condition = np.ones(n)
        self.status = np.zeros(n, dtype=np.int8)
        self.coverage = np.ones(n)
        self.surface = np.zeros(nf, dtype=bool)
        self._no_surface = np.zeros(nf, dtype=bool)  # number_density's mask where no particle is left out
        self._support = np.empty(nf)
        self.held = self.surface  # surface particles whose p and ρ are set: all (imposed), those below ρ0 (implicit)
        # ρ of the surface pressure (physics.surface_pressure), read where held: none without a free surface
        self._rho_surface = np.full(nf if spec.free_surface is not None else 0, self.rho0)
        self._self_kernel = np.array([kernel_value(0.0, h, 2, spec.discretisation.kernel)[0] for h in scene.h[:nf]]) \
            if spec.stabilisers.density_reinitialisation is not None else None
        self.search_radius = (SUPPORT + SKIN) * scene.h
        self._rebuild_moved2 = (0.5 * SKIN * self.h.min()) ** 2
        self.plan = compile_plan(spec)
        plan = self.plan
        # W_ij ΔV_j over the whole list is needed at the walls (pressure) and, for the Shepard filter, in the fluid
        self._weights_from = 0 if plan.shepard_weights else nf
        self.blend = spec.discretisation.viscous_blend if self.mu > 0.0 else 0.0
        # gradients at the walls feed only the strain rate there (the nested viscous operator); wall
        # particles list only fluid neighbours (wall pressure, Shepard weights) unless gradients are taken there
        self._gradient_rows = n if plan.nested else nf
        stab = spec.stabilisers
        self._pair_symmetric = spec.discretisation.sph_pressure == "symmetric" and not plan.nested
        self._p_symmetric = np.zeros(n) if plan.symmetric_gauge else self.p  # the p the symmetric ∇p takes
        self._delta = stab.delta_sph.delta if stab.delta_sph is not None else 0.0
        self._correction = {"none": NO_CORRECTION, "fourtakas": FOURTAKAS, "antuono": ANTUONO}[
            stab.delta_sph.correction] if stab.delta_sph is not None else NO_CORRECTION
        self._gamma = spec.eos.gamma if isinstance(spec.eos, TaitEOS) else 1.0  # dp/dρ ∝ ρ^(γ−1)
        # along a periodic axis no pressure gradient can hold the body force (it drives the flow)
        self._held_force = np.where(self.box.length > 0.0, 0.0, self.body_force)
        av = stab.artificial_viscosity
        self._alpha, self._wall_alpha = (av.alpha, av.wall_alpha) if av is not None else (0.0, 0.0)
        wf = spec.wall_force
        self._wall_force = (wf.strength, wf.cutoff, wf.n1, wf.n2) if wf is not None else (0.0, 0.0, 0, 0)
        self._passes = tuple(_PASSES[p.key] for p in plan.passes)
        self._every_step = tuple(not p.once for p in plan.passes)
        # the active pairs, compact (operators._gradient_weights_2d): sized by the first call's count
        self._chunk_used = np.zeros(chunk_count(n), dtype=np.int64)
        self._chunk_start = np.zeros(chunk_count(n) + 1, dtype=np.int64)
        self.active_start = np.empty(n, dtype=np.int32)  # offsets into the pair arrays: < 2³¹ pairs
        self.active_end = np.empty(n, dtype=np.int32)
        self._allocate_pair_arrays(0)
        self.pass_seconds: dict[str, float] | None = None  # a dict: derivatives() adds each pass's wall time
        self._moved = np.zeros((nf, 2))  # displacement since the neighbour list was built
        self._max_moved2 = np.inf  # its largest |·|²; inf: no list yet
        self.rebuilds = 0
        self.eulerian = spec.discretisation.frame == "eulerian"
        self.upwinding = spec.discretisation.upwinding
        # ∇ρ feeds the convective term (Eulerian frame) and Antuono's δ-SPH correction
        self.grad1 = np.empty((n, 4 if plan.density_gradient else 3, 2))  # ∇ of v^x, v^y, p (, ρ)
        # ρ with the walls' from their pressure, for ∇ρ (plan.wall_rho_from_p)
        self._density_field = np.empty(n if plan.wall_rho_from_p else 0)
        self._shift = np.empty((nf if spec.stabilisers.particle_shifting is not None else 0, 2))
        tv = spec.discretisation.transport_velocity
        self.transport_shift = np.zeros((nf if tv is not None else 0, 2))  # ṽ − v of the last drift
        self._transport_acc = np.zeros_like(self.transport_shift)
        self._carried = np.zeros_like(self.transport_shift)  # ṽ = v + the shift: the velocity the drift carries
        self.background_pressure = (tv.background_pressure or self.rho0 * self.c**2) if tv is not None else 0.0
        self.eps = np.empty((n if plan.nested else 0, 3))
        lines = np.concatenate([wall_lines(w) for w in spec.geometry.walls] or [np.empty((0, 2, 2))])
        self._wall_ends = (np.ascontiguousarray(lines[:, 0]), np.ascontiguousarray(lines[:, 1]))
        self._x_checked = self.x[:nf].copy()  # positions at the last check (wall crossings)
        self._crossed = np.zeros(nf, dtype=bool)
        self._wall_prescribed = scene.v[nf:].copy()
        self._packing_start = None  # mean interior number density of the first frame
        # m_i/ΔV_i⁰ of the summation density (plan pass "summation_density"), None without it
        self._start_density = self.mass / scene.volume[:nf] if "summation_density" in plan else None
        if self._start_density is not None:  # ρ from the positions at the start too (a lattice's Σ_j W_ij ΔV_j⁰ ≠ 1)
            self._neighbours(self.x)
            summation_density(self._start_density, self._start_support(self.x), out=self.rho[:nf])

    def _neighbours(self, x):
        """The Verlet list: radius (2 + SKIN) h, rebuilt once a particle has moved SKIN·h/2."""
        if self._max_moved2 > self._rebuild_moved2:
            self.start, self.index = _build(x, self.search_radius, self.box.lo, self.box.length,
                                            self._gradient_rows)
            self.weight = np.empty(self.index.size)  # W_ij ΔV_j in the list's layout (walls, Shepard filter)
            self._moved[:] = 0.0
            self._max_moved2 = 0.0
            self.rebuilds += 1

    def _allocate_pair_arrays(self, pairs):
        """The per-pair weights for ``pairs`` active pairs (compact, operators._gradient_weights_2d) with head-room."""
        pairs = int(pairs * PAIR_CAPACITY_HEADROOM)
        self.active = np.empty(pairs, dtype=np.int32)  # pairs inside the support
        self.grad_weight = np.empty((pairs, 2), dtype=self.spec.discretisation.gradient_weight_precision)
        self.dw_r = np.empty(pairs if self.plan.pair_kernel else 0)
        self.pair_weight = np.empty(pairs if self.plan.pair_weights else 0)  # W_ij ΔV_j of the active pairs
        self.laplacian_weight = np.empty(pairs if "laplacian_weights" in self.plan else 0)

    # -- checkpoints -------------------------------------------------------------------------
    def state(self) -> dict[str, object]:
        """Every array and number of the solver, for a checkpoint (see fpm_core/checkpoint.py).

        Taken generically, so that state a stabiliser adds is never forgotten; left out are
        the scratch arrays each step overwrites before reading them and, with moving particles,
        the pair weights that every derivatives call recomputes from the saved list.
        """
        skip = _SCRATCH if self.eulerian else _SCRATCH | _PAIR_ARRAYS
        state = {}
        for name, value in vars(self).items():
            if name in skip:
                continue
            if value is None or isinstance(value, (np.ndarray, bool, int, float, np.generic)):
                state[name] = value
            elif isinstance(value, tuple) and value and all(isinstance(a, np.ndarray) for a in value):
                state[name] = value
        return state

    def restore(self, state: dict[str, object]) -> None:
        """Continue from ``state()`` of a solver of the same spec, scene and dt."""
        missing = sorted(set(self.state()) - set(state))
        if missing:
            raise ValueError(f"the checkpoint lacks solver state {missing}: written by another fpmflow version")
        for name, value in state.items():
            setattr(self, name, value)
        self.rho, self.v = self._now  # one pair of arrays, as in a run from the start
        if not self.eulerian and hasattr(self, "index"):
            self.weight = np.empty(self.index.size)

    # -- physics -----------------------------------------------------------------------------
    def pressure(self, rho: np.ndarray) -> np.ndarray:
        eos = self.spec.eos
        if isinstance(eos, TaitEOS):
            return pressure_tait(rho, self.rho0, self.c, eos.gamma)
        return pressure_linear(rho, self.c)

    def density(self, p: np.ndarray) -> np.ndarray:
        """Inverse EOS: ρ for pressure p (Eq. 25 or 26 solved for ρ)."""
        eos = self.spec.eos
        if isinstance(eos, TaitEOS):
            b = self.rho0 * self.c**2 / eos.gamma
            return self.rho0 * (1.0 + p / b) ** (1.0 / eos.gamma)
        return p / self.c**2

    def derivatives(self, x, v, rho):
        """Dρ/Dt and Dv/Dt of the fluid particles at (x, v, ρ) — Eq. 20, by the passes of ``self.plan``."""
        first = self.step_index == 0
        for run_pass, every_step, p in zip(self._passes, self._every_step, self.plan.passes):
            if every_step or first:
                if self.pass_seconds is None:
                    run_pass(self, x, v, rho)
                else:
                    start = time.perf_counter()
                    run_pass(self, x, v, rho)
                    self.pass_seconds[p.key] = self.pass_seconds.get(p.key, 0.0) + time.perf_counter() - start
        return self.drho, self.dv

    # the passes (fpm_core/plan.py names them, in this order)
    def _weights(self, x, v, rho):
        if not self.eulerian:
            self.volume[: self.nf] = self.mass / rho[: self.nf]
        self._neighbours(x)
        while not _gradient_weights_2d(x, self.volume, self.h, self.box.length, self.start, self.index, self.kernel,
                                       self.method, DEFAULT_MAX_CONDITION, self._weights_from, self._gradient_rows,
                                       self.weight, self._chunk_used, self._chunk_start, self.active,
                                       self.grad_weight, self.dw_r, self.pair_weight, self.active_start,
                                       self.active_end, self.condition, self.status, self.coverage):
            self._allocate_pair_arrays(self._chunk_start[-1])  # a chunk outgrew its share: room, and again

    def _laplacian(self, x, v, rho):
        _laplacian_weights(x, self.volume, self.h, self.box.length, self.active_start, self.active_end, self.active,
                           self.kernel, self.nf, self.laplacian_weight)

    def _pressure(self, x, v, rho):
        self.p[: self.nf] = self.pressure(rho[: self.nf])

    def _tensile_clamp(self, x, v, rho):
        tensile_clamp(self.p, self.p_ref, self.nf)

    def _free_surface(self, x, v, rho):
        """The free-surface particles and, imposed, the dynamic condition p = p(ρ0) at the surface."""
        nf, fs = self.nf, self.spec.free_surface
        self.surface = self.coverage[:nf] < fs.threshold
        if fs.scan:
            free_surface_scan(x, self.box.length, self.start, self.index, self.volume, self.h, self.kernel,
                              self.coverage[:nf] < SURE_SURFACE, nf, self.surface)
        if fs.connected_air:
            support = self._start_support(x)
            connected_air_surface(x, self.scene.spacing, float(self.h.max()), nf, support >= FULL_SUPPORT,
                                  self.surface)
        if fs.condition == "implicit":  # the symmetric ∇p holds p = 0 outside (spec.FreeSurface.condition)
            self.held = self.surface & (rho[:nf] < self.rho0)  # no tension: held at ρ0, not let expand
            self.p[:nf][self.held] = self.p_ref
            self._rho_surface[self.held] = self.rho0
            return
        self.held = self.surface
        surface_pressure(x, self.box.length, self.start, self.index, self.volume, self.h, self.kernel, self.surface,
                         self.body_force, self.rho0, self.p_ref, nf, self.p)
        self._rho_surface[self.surface] = self.density(self.p[:nf][self.surface])

    def _start_support(self, x):
        """Σ_j W_ij ΔV_j⁰ of every fluid particle (physics.number_density with no surface), in a reused array."""
        number_density(x, self.box.length, self.start, self.index, self.scene.volume, self.h, self.kernel,
                       self._no_surface, self.nf, self._support)
        return self._support

    def _wall_pressure(self, x, v, rho):
        wall_pressure(x, self.box.length, self.start, self.index, self.weight, self.nf, self.p, rho, self.body_force,
                      self.p_ref)

    def _wall_velocity(self, x, v, rho):
        """The wall rows of v: the fluid's tangential velocity (free slip) or 2 v_wall − the fluid's (extrapolated)."""
        wall_velocity(self.start, self.index, self.weight, self.nf, self._wall_prescribed, self.scene.wall_tangent,
                      self.scene.free_slip, self.scene.extrapolated_no_slip, v)

    def _continuity_rate(self, gradients_pass: bool = False):
        """Where Eq. 20a's Dρ/Dt goes: drho, or nowhere (no rows) where the summation density replaces it (drho
        then stays zero) and, for the gradients pass, where the kernel form's own pass writes it."""
        elsewhere = gradients_pass and "kernel_continuity" in self.plan
        return self.drho if self.plan.continuity and not elsewhere else self.drho[:0]

    def _gradients(self, x, v, rho):
        density = rho if self.plan.density_gradient else rho[:0]  # ∇ρ only where the plan needs it
        if self._density_field.size:
            density = self._density_field
            density[: self.nf] = rho[: self.nf]
            density[self.nf:] = self.density(self.p[self.nf:])
        momentum_here = not (self.plan.nested or self.spec.discretisation.sph_pressure == "symmetric")
        _first_pass(v, self.p, density, self.active_start, self.active_end, self.active, self.grad_weight, rho,
                    self.body_force, self.nf, self._gradient_rows, momentum_here, self.grad1, self.eps,
                    self._continuity_rate(gradients_pass=True), self.dv)

    def _kernel_continuity(self, x, v, rho):
        """Eq. 20a in the kernel form (discretisation.continuity = "kernel") replaces the gradients pass's Dρ/Dt."""
        kernel_continuity(x, self.box.length, self.active_start, self.active_end, self.active, v, rho, self.volume,
                          self.h, self.kernel, self.nf, self.drho)

    def _symmetric_p(self):
        """p for the symmetric ∇p: p − p(ρ0) where the plan says so (plan.symmetric_gauge), else p itself."""
        if self.plan.symmetric_gauge:
            np.subtract(self.p, self.p_ref, out=self._p_symmetric)
        return self._p_symmetric

    def _symmetric_pressure(self, x, v, rho):
        """The symmetric ∇p (Monaghan 1994) replaces the difference form before the nested viscous pass."""
        sph_symmetric_pressure_gradient(x, self.box.length, self.active_start, self.active_end, self.active,
                                        self._symmetric_p(), rho, self.volume, self.h, self.kernel, self.nf,
                                        self.grad1[:, 2])

    def _nested_viscous(self, x, v, rho):
        """Eq. 21, the share (1 − blend) of the viscous term; the strain rate is the gradients pass's."""
        _viscous_pass(self.eps, self.active_start, self.active_end, self.active, self.grad_weight, rho, self.grad1,
                      (1.0 - self.blend) * self.mu, self.body_force, self.nf, self.dv)

    def _pair_terms(self, x, v, rho):
        """Stabilisers, wall force, the reversed self-coupling, and ρ̇ = 0 on the held free surface (ρ stays that of
        its p)."""
        grad_rho = self.grad1[:, 3] if self.plan.density_gradient else self.grad1[:0, 0]
        symmetric_p = self._symmetric_p() if self._pair_symmetric else self.p
        _pair_pass(x, v, self.box.length, self.active_start, self.active_end, self.active, self.dw_r, symmetric_p, rho,
                   self.volume, self.h, self.c, self.body_force, self.nf, self._pair_symmetric, self._delta,
                   self._correction, self.rho0, self._gamma, self._held_force, grad_rho, self._alpha,
                   self._wall_alpha, *self._wall_force, self.held, self.plan.pair_weights, self.grad_weight,
                   self.pair_weight, self.grad1[:, 2], self.drho, self.dv)

    def _direct_viscous(self, x, v, rho):
        direct_viscous(rho, v, self.active_start, self.active_end, self.active, self.laplacian_weight,
                       self.blend * self.mu, self.nf, self.dv)

    def _convection(self, x, v, rho):
        convection(v, self.grad1, self.nf, self.drho, self.dv)

    def _upwinding(self, x, v, rho):
        upwind_dissipation(x, self.box.length, v, rho, self.grad1, self.active_start, self.active_end, self.active,
                           self.grad_weight, self.nf, self.upwinding, self.drho, self.dv)

    def _bulk_viscosity(self, x, v, rho):
        """(ζ/ρ) ∇(∇·v) (spec.stabilisers.bulk_viscosity) from the gradients pass's ∇v: damps sound."""
        bulk_viscosity(self.active_start, self.active_end, self.active, self.grad_weight, self.grad1,
                       self.spec.stabilisers.bulk_viscosity, self.nf, self.dv)

    def _transport_velocity(self, x, v, rho):
        """Adami et al. (2013): the background-pressure acceleration and the artificial-stress terms."""
        transport_velocity(self.active_start, self.active_end, self.active, self.grad_weight, rho, v,
                           self.transport_shift, self.background_pressure, self.nf, self._transport_acc,
                           self._continuity_rate(), self.dv)

    def shift(self, v_half) -> None:
        """Particle shifting of the interior (spec.stabilisers.particle_shifting), velocity carried by δr·∇v."""
        nf = self.nf
        shifting = self.spec.stabilisers.particle_shifting
        movable, tangential = np.ones(nf, dtype=bool), np.zeros(nf, dtype=bool)
        if self.spec.free_surface is not None and shifting.surface == "interior":
            movable = ~self.surface
        elif self.spec.free_surface is not None:
            tangential = self.surface | self._beside_surface()
        dr = self._shift
        particle_shift(self.x, v_half, self.box.length, self.start, self.index, self.volume, self.h, self.kernel,
                       self.scene.spacing, shifting.strength, self.dt, movable, tangential, nf, dr)
        v_half += np.einsum("iba,ia->ib", self.grad1[:nf, :2], dr)
        self._max_moved2 = _drift(self.x, self._moved, dr, 1.0, self.box.lo, self.box.length)

    def _beside_surface(self) -> np.ndarray:
        """Fluid particles with a free-surface particle within 2h (from the neighbour list)."""
        nf = self.nf
        owner = np.repeat(np.arange(nf), np.diff(self.start[: nf + 1]))
        j = self.index[: self.start[nf]]
        fluid = j < nf
        owner, j = owner[fluid], j[fluid]
        d = self.x[owner] - self.x[j]
        length = self.box.length
        d -= np.where(length > 0.0, length * np.round(d / np.where(length > 0.0, length, 1.0)), 0.0)  # minimum image
        near = self.surface[j] & (np.einsum("ij,ij->i", d, d) < (SUPPORT * self.h[owner]) ** 2)
        return np.bincount(owner[near], minlength=nf) > 0

    def reinitialise_density(self) -> None:
        """Shepard filter of the half-step density (uses the weights of the last derivatives call)."""
        rho_half = self._half[0]
        rho = np.concatenate([rho_half, self.rho[self.nf:]])
        self_weight = self.volume[: self.nf] * self._self_kernel
        shepard_density(self.start, self.index, self.weight, rho, self_weight, self.nf, rho_half)

    def sum_density(self) -> None:
        """The half-step ρ from the positions after the drift (discretisation.density = "summation"); Dρ/Dt is
        not computed (it stays zero), so the ρ predicted for the new time is that sum."""
        self._neighbours(self.x)
        summation_density(self._start_density, self._start_support(self.x), out=self._half[0])

    # -- leapfrog (Eqs. 22-24) ---------------------------------------------------------------
    def predicted(self) -> tuple[np.ndarray, np.ndarray]:
        """ρ and v at the current time t (Eq. 23); the initial state before the first step.

        Formed once per step into the same two arrays, the solver's own ρ and v (not copies):
        valid until the next step.
        """
        if self._half is None:
            return self.rho, self.v
        if self._stale:
            _predict(*self._half, self.drho, self.dv, 0.5 * self.dt, *self._now)
            self._stale = False
        return self._now

    def step(self) -> None:
        nf, dt = self.nf, self.dt
        rho, v = self.predicted()
        drho, dv = self.derivatives(self.x, v, rho)
        kick = dt  # Eq. 24
        if self._half is None:  # Eq. 22: half-step start
            self._half = (rho[:nf].copy(), v[:nf].copy())
            kick = 0.5 * dt
        _kick(*self._half, drho, dv, kick, self.held, self._rho_surface)  # held surface: the ρ of its pressure
        self._stale = True
        v_half = self._half[1]
        if self.transport_shift.size:  # Adami et al. (2013): drift with ṽ = v + ½ dt ã
            np.multiply(0.5 * dt, self._transport_acc, out=self.transport_shift)
            np.add(v_half, self.transport_shift, out=self._carried)
            self._max_moved2 = _drift(self.x, self._moved, self._carried, dt, self.box.lo, self.box.length)
        elif not self.eulerian:
            self._max_moved2 = _drift(self.x, self._moved, v_half, dt, self.box.lo, self.box.length)
            if self.spec.stabilisers.particle_shifting is not None:
                self.shift(v_half)
        self.step_index += 1
        self.t = self.step_index * dt
        reinit = self.spec.stabilisers.density_reinitialisation
        if reinit is not None and self.step_index % reinit.every == 0:
            self.reinitialise_density()
        if self._start_density is not None:
            self.sum_density()

    # -- measurements ------------------------------------------------------------------------
    def frame(self, fields) -> dict[str, np.ndarray]:
        rho, v = self.predicted()
        data = {"position": self.x.copy(), "velocity": v.copy()}
        available = {
            "density": lambda: rho.copy(),
            "pressure": lambda: self.frame_pressure(rho),
            "kind": lambda: self.scene.kind.copy(),
            "volume": lambda: self.volume.copy(),
            "condition": lambda: self.condition.copy(),
            "free_surface": lambda: np.concatenate([self.surface, np.zeros(self.scene.count - self.nf, bool)]),
        }
        for name in fields:
            data[name] = available[name]()
        return data

    def frame_pressure(self, rho) -> np.ndarray:
        p = self.p.copy()
        p[: self.nf] = self.pressure(rho[: self.nf])
        if self.spec.stabilisers.tensile_clamp:
            tensile_clamp(p, self.p_ref, self.nf)
        if self.spec.free_surface is not None:
            p[: self.nf][self.held] = self.p[: self.nf][self.held]
        return p

    def diagnostics(self) -> dict[str, float]:
        rho, v = self.predicted()
        nf = self.nf
        speed2 = np.einsum("ij,ij->i", v[:nf], v[:nf])
        return {
            "kinetic_energy": float(0.5 * np.dot(self.mass, speed2)),
            "max_density_deviation": float(np.max(np.abs(rho[:nf] / self.rho0 - 1.0))),
            "max_speed": float(np.sqrt(speed2.max())),
            "mach": float(np.sqrt(speed2.max()) / self.c),
            "fallback_count": float(np.count_nonzero(self.status)),
            "packing": self.packing(),
            **self.measures(),
        }

    def packing(self) -> float:
        """Mean interior number density Σ_j W_ij ΔV_j⁰ (physics.number_density) over its value in the first
        frame: 1 as started, above 1 where particles clump (the density need not show it)."""
        nf = self.nf
        n = np.empty(nf)
        number_density(self.x, self.box.length, self.start, self.index, self.scene.volume, self.h, self.kernel,
                       self.surface, nf, n)
        interior = n[np.isfinite(n)]
        mean = float(interior.mean()) if interior.size else math.nan
        if self._packing_start is None:
            self._packing_start = mean
        return mean / self._packing_start

    def measures(self) -> dict[str, float]:
        """The diagnostics a spec declares (``output.measures``), from the current positions."""
        x = self.x[: self.nf]
        half = 0.5 * self.scene.spacing
        out = {}
        for m in self.spec.output.measures:
            if isinstance(m, SurgeFront):
                out["surge_front"] = float((x[:, 0].max() + half - m.wall_x) / m.scale)
            elif isinstance(m, WaterHeight):
                near = (x[:, 0] >= m.wall_x) & (x[:, 0] < m.wall_x + m.width)
                top = x[near, 1].max() + half if near.any() else m.floor_y
                out["water_height"] = float((top - m.floor_y) / m.scale)
            else:
                out["t_star"] = self.t / m.scale
        return out

    def check(self) -> None:
        """Raise RunError if the state is no longer physical."""
        rho, v = self.predicted()
        nf = self.nf
        lo, hi = self.scene.bounds[:, 0], self.scene.bounds[:, 1]
        if _state_ok(rho, v, self.x, nf, self.rho0, MAX_DENSITY_DEVIATION, lo, hi):
            return  # the usual case, in one pass; the tests below name what went wrong
        bad = ~(np.isfinite(rho[:nf]) & np.isfinite(v[:nf]).all(axis=1) & np.isfinite(self.x[:nf]).all(axis=1))
        if bad.any():
            raise RunError(self.step_index, self.t, "non-finite density, velocity or position", np.flatnonzero(bad))
        dev = np.abs(rho[:nf] / self.rho0 - 1.0)
        if dev.max() > MAX_DENSITY_DEVIATION:
            worst = np.flatnonzero(dev > MAX_DENSITY_DEVIATION)
            raise RunError(self.step_index, self.t, f"|rho/rho0 - 1| = {dev.max():.3g} exceeds "
                           f"{MAX_DENSITY_DEVIATION} (time step or sound speed too large for the flow?)", worst)
        out = np.flatnonzero(((self.x[:nf] < lo) | (self.x[:nf] > hi)).any(axis=1))
        if out.size:
            raise RunError(self.step_index, self.t, "particles left the domain (through a wall?)", out)

    def check_wall_force_at_start(self) -> None:
        """Refuse a scene whose wall force (Section 5.1) would throw fluid particles off at the start.

        The force is meant to act only on a particle that comes closer to a wall particle than
        r0; one that starts closer (a lattice cut by a sloping or curved wall) is pushed with
        D (r0/r)^n1 / r. Where that moves it more than MAX_START_KICK spacings in one time step
        (a dt²), the run blows up within a few steps; below, it is a kick the flow recovers from.
        """
        wf = self.spec.wall_force
        nf = self.nf
        start, index = _build(self.x, np.full(self.scene.count, wf.cutoff), self.box.lo, self.box.length, nf)
        force = np.empty((nf, 2))
        repulsive_force(self.x, self.box.length, start, index, nf, wf.strength, wf.cutoff, wf.n1, wf.n2, force)
        kick = np.hypot(force[:, 0], force[:, 1]) * self.dt**2 / self.scene.spacing  # in spacings per step
        if kick.max() > MAX_START_KICK:
            worst = int(np.argmax(kick))
            closest = float(np.sqrt(((self.x[nf:] - self.x[worst]) ** 2).sum(axis=1)).min())
            raise ValueError(
                f"wall_force: {np.count_nonzero(kick > MAX_START_KICK)} fluid particles start so far inside its "
                f"cutoff r0 = {wf.cutoff:.4g} m of a wall particle that the force would move them up to "
                f"{kick.max():.3g} spacings in the first time step (the closest, particle {worst}, starts "
                f"{closest:.3g} m from one): lower wall_force.cutoff to at most the closest start distance, move "
                f"the walls half a spacing out from the fluid, or leave wall_force out (the wall pressure alone "
                f"holds the fluid)")

    def check_transport_walls_at_start(self) -> None:
        """Refuse a transport velocity or a summation density (Adami et al. 2013) beside walls that do not fill
        the kernel support evenly.

        The background push −(p_b/ρ) Σ_j g_ij vanishes only where a particle's support is full and even; a
        wall of too few rows (or one half a spacing too close) leaves Σ_j W_ij ΔV_j⁰ off 1 there, and p_b =
        ρ0 c² then drives the fluid into or off the wall within a few tens of steps, even at rest (measured:
        1.2 m/s after 0.02 s in a channel at rest between single wall rows); the summation density m_i Σ_j W_ij
        would read the same deficit as an expansion, and its pressure would move water at rest.
        """
        nf = self.nf
        self._neighbours(self.x)
        support = self._start_support(self.x)
        owner = np.repeat(np.arange(self.start.size - 1), np.diff(self.start))
        near_wall = np.bincount(owner[self.index >= nf], minlength=self.start.size - 1)[:nf] > 0
        interior = support[~near_wall]
        lattice = float(np.median(interior)) if interior.size else 1.0
        off = near_wall & (np.abs(support / lattice - 1.0) > 1.0 - FULL_SUPPORT)
        if off.any():
            option = "transport_velocity" if self.spec.discretisation.transport_velocity is not None else "density"
            raise ValueError(
                f"discretisation.{option}: {np.count_nonzero(off)} fluid particles next to a wall have a "
                f"kernel support the walls do not fill evenly (Σ W ΔV from {support[off].min():.3g} to "
                f"{support[off].max():.3g}, {lattice:.3g} in the bulk): the background pressure or the summed "
                f"density would push them into or off the wall even at rest. Give each wall rows of particles on "
                f"the fluid's lattice, as many as the support 2h reaches (the cavity preset's Lagrangian frame has "
                f"three), or leave transport_velocity out and the density to the continuity equation")

    def check_walls(self) -> None:
        """Raise RunError if a fluid particle crossed a wall segment since the last call (every step: one
        pass over particles × segments)."""
        if not self._wall_ends[0].size:
            return
        x = self.x[: self.nf]
        if _crossed_walls(self._x_checked, x, self.box.length, *self._wall_ends, self._crossed):
            raise RunError(self.step_index, self.t, "fluid particles crossed a wall", np.flatnonzero(self._crossed))
        self._x_checked[:] = x


_PASSES = {
    "weights": FlowSolver._weights,
    "laplacian_weights": FlowSolver._laplacian,
    "pressure": FlowSolver._pressure,
    "tensile_clamp": FlowSolver._tensile_clamp,
    "free_surface": FlowSolver._free_surface,
    "wall_pressure": FlowSolver._wall_pressure,
    "wall_velocity": FlowSolver._wall_velocity,
    "gradients": FlowSolver._gradients,
    "kernel_continuity": FlowSolver._kernel_continuity,
    "symmetric_pressure": FlowSolver._symmetric_pressure,
    "nested_viscous": FlowSolver._nested_viscous,
    "pair_terms": FlowSolver._pair_terms,
    "direct_viscous": FlowSolver._direct_viscous,
    "bulk_viscosity": FlowSolver._bulk_viscosity,
    "transport_velocity": FlowSolver._transport_velocity,
    "convection": FlowSolver._convection,
    "upwinding": FlowSolver._upwinding,
}
"""The implementation of each pass fpm_core.plan.compile_plan may name."""


def run(spec: CaseSpec, out_dir, progress: Callable[[Progress], None] | None = None, resume: bool = False) -> Result:
    """Run a case, writing frames to ``out_dir/results.vtkhdf`` (and VTU frames); returns the Result.

    Checkpoints go to ``out_dir/checkpoint.npz`` as ``spec.output.checkpoint`` says. With
    ``resume``, the run continues from that checkpoint (the frames after it are dropped and
    computed again, identically); a spec that differs from the checkpoint's other than in
    ``time.t_end`` (which may be raised) or ``output.checkpoint`` is refused with ValueError.
    Without a checkpoint in ``out_dir``, a resume starts at t = 0.
    """
    wall_start = time.perf_counter()
    scene = build_scene(spec)
    threads = numba.get_num_threads()
    numba.set_num_threads(threads if scene.count >= PARALLEL_MIN_PARTICLES else 1)
    try:
        return _run(spec, scene, Path(out_dir), progress, wall_start, resume)
    finally:
        numba.set_num_threads(threads)


def _run(spec, scene, out_dir, progress, wall_start, resume) -> Result:
    _check_periodic_length(spec, float(scene.h.max()))
    dt = resolve_time_step(spec, float(scene.h.max()))
    n_steps = _step_count(spec.time.t_end, dt)
    solver = FlowSolver(spec, scene, dt)
    saved = checked_for_resume(out_dir, spec, dt) if resume else None
    if saved is None and spec.wall_force is not None:
        solver.check_wall_force_at_start()  # before anything is written
    adami = spec.discretisation.transport_velocity is not None or spec.discretisation.density == "summation"
    if saved is None and adami and spec.geometry.walls:
        solver.check_transport_walls_at_start()
    fields = list(spec.output.fields)
    meta = {"version": __version__, "method": spec.discretisation.method, "dt": dt, "n_steps": n_steps,
            "particles": scene.count, "fluid_particles": scene.fluid_count, "sound_speed": solver.c,
            "h": float(scene.h.max()), "status": "running"}
    if saved is not None:
        solver.restore(saved.solver_state)
        meta["resumed_at_step"] = saved.step
    else:
        checkpoint_path(out_dir).unlink(missing_ok=True)  # an earlier run's, like the results file overwritten
    writer = ResultWriter(out_dir, spec_json=spec.to_json(), dim=2, fields=fields, vtu=spec.output.vtu,
                          metadata=meta, keep_frames=None if saved is None else saved.frames)
    first_step = solver.step_index
    clock = CheckpointClock(spec.output.checkpoint, first_step)
    last_report = -math.inf
    rate_from: tuple[float, int] | None = None  # (time, step) once the first step is done

    def report(force=False):
        nonlocal last_report, rate_from
        now = time.perf_counter()
        done = solver.step_index
        if rate_from is None and done > first_step:
            rate_from = (now, done)  # the ETA leaves out set-up and the first step (compiling)
        if progress is None or (not force and now - last_report < PROGRESS_INTERVAL_S):
            return
        last_report = now
        eta = None
        if rate_from is not None and done > rate_from[1]:
            eta = (now - rate_from[0]) / (done - rate_from[1]) * (n_steps - done)
        progress(Progress(done, n_steps, solver.t, spec.time.t_end, now - wall_start, eta, writer.n_frames))

    last_frame_step = first_step if saved is not None else None

    def write():
        nonlocal last_frame_step
        writer.write_frame(solver.step_index, solver.t, solver.frame(fields), solver.diagnostics())
        last_frame_step = solver.step_index

    def save_checkpoint():
        writer.sync()
        write_checkpoint(out_dir, Checkpoint(spec.to_json(), dt, solver.step_index, solver.t, writer.n_frames,
                                             solver.state()))
        clock.saved(solver.step_index)

    try:
        if saved is None:
            solver.derivatives(solver.x, solver.v, solver.rho)  # fills pressure etc. for frame 0
            write()
        report(force=True)
        while solver.step_index < n_steps:
            solver.step()
            solver.check()
            solver.check_walls()
            if solver.step_index % spec.output.every == 0 or solver.step_index == n_steps:
                write()
                report(force=True)
            else:
                report()
            if clock.due(solver.step_index):
                save_checkpoint()
        had_one = saved is not None or clock.last_step > first_step
        if spec.output.checkpoint is not None and had_one and clock.last_step != solver.step_index:
            save_checkpoint()  # the end, of a run long enough to have had one: a later t_end continues from here
    except RunError as err:
        if last_frame_step != solver.step_index:
            write()  # the offending state, as the last frame
        writer.close({"status": "failed", "error": str(err), "wall_s": time.perf_counter() - wall_start})
        raise
    except BaseException as err:
        writer.close({"status": "stopped", "error": repr(err), "wall_s": time.perf_counter() - wall_start})
        raise
    writer.close({"status": "ok", "wall_s": time.perf_counter() - wall_start})
    return Result.open(out_dir)
