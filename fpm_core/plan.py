"""What a case computes each step: its spec compiled once into an ordered list of passes.

``compile_plan(spec)`` makes every decision about which terms a scene needs and which of them
share one loop over the particle pairs; ``FlowSolver.derivatives`` runs the passes in order,
and ``fpmflow explain`` prints them (``Plan.describe``). A term the spec does not declare has
no pass, so it costs nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

from .spec import CaseSpec


@dataclass(frozen=True)
class Pass:
    """One loop of a step: ``key`` names its FlowSolver implementation."""

    key: str
    computes: str
    source: str
    writes: tuple[str, ...]
    loop: str  # "pair": a sweep over every particle's neighbours; "particle": one value each
    terms: tuple[str, ...] = ()  # the terms a fused pair loop adds up
    once: bool = False  # fixed particles (Eulerian frame): computed at the first step, reused
    every: int = 1  # steps between two runs (after-kick corrections)


@dataclass(frozen=True)
class Plan:
    passes: tuple[Pass, ...]  # the right-hand side, Eq. 20 (``FlowSolver.derivatives``)
    after_kick: tuple[Pass, ...]  # corrections of the half-step state (``FlowSolver.step``)
    nested: bool  # the nested viscous term (Eq. 21): gradients also at the wall particles
    density_gradient: bool  # ∇ρ is formed with ∇v and ∇p
    wall_rho_from_p: bool  # the walls' ρ in ∇ρ is that of their (extrapolated) pressure, not ρ0
    pair_kernel: bool  # W'/r of every pair is kept for the fused pair loop
    pair_weights: bool  # W_ij ΔV_j of every pair is kept for the fused pair loop (the self-coupling term)
    shepard_weights: bool  # W_ij ΔV_j also in the fluid rows (density re-initialisation)
    symmetric_gauge: bool  # the symmetric ∇p takes p − p(ρ0) (a pressure p(ρ0) ≠ 0)
    continuity: bool  # Dρ/Dt from Eq. 20a (and the transport velocity's −ρ∇·(ṽ − v)); not with the summed density

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.passes + self.after_kick)

    def __contains__(self, key: str) -> bool:
        return key in self.keys

    def pair_loops(self) -> int:
        """Sweeps over the pairs per step (after the first step, for fixed particles)."""
        return sum(p.loop == "pair" and not p.once and p.every == 1 for p in self.passes + self.after_kick)

    def describe(self) -> str:
        """The plan as text, a pass a line with its equation, what it writes and the terms it fuses."""
        lines = ["right-hand side (Eq. 20):"]
        for n, p in enumerate(self.passes + self.after_kick, 1):
            if n == len(self.passes) + 1:
                lines.append("after the kick and drift (Eqs. 22-24):")
            when = "first step" if p.once else "every step" if p.every == 1 else f"every {p.every} steps"
            lines.append(f"{n:2d}. {p.key:<18} {p.computes} [{p.source}]")
            lines.append(f"    {'':<18} {p.loop} loop, {when}; writes {', '.join(p.writes)}")
            for term in p.terms:
                lines.append(f"    {'':<18} + {term}")
        lines.append(f"{self.pair_loops()} pair loop(s) per step")
        return "\n".join(lines)


def compile_plan(spec: CaseSpec) -> Plan:
    """The passes ``spec`` needs, in the order a step runs them."""
    d, stab = spec.discretisation, spec.stabilisers
    eulerian = d.frame == "eulerian"
    viscous = spec.fluid.nu > 0.0
    nested = viscous and d.viscous_blend < 1.0
    direct = viscous and d.viscous_blend > 0.0
    symmetric = d.sph_pressure == "symmetric"
    delta = stab.delta_sph
    antuono = delta is not None and delta.correction == "antuono"
    density_gradient = eulerian or antuono
    continuity = d.density == "continuity"  # the summation density replaces Dρ/Dt: it is not computed
    in_gradients = continuity and d.continuity == "method"  # Eq. 20a in the gradients pass (else the kernel form's)
    av = stab.artificial_viscosity
    walls = bool(spec.geometry.walls)

    # the symmetric form is not invariant to a constant pressure: where a support is cut (a free surface, a
    # single wall row) a background (the linear EOS's p(ρ0) = c² ρ0, Eq. 26) pushes particles out or into the wall
    symmetric_gauge = symmetric and spec.eos.kind == "linear"
    symmetric_term = "∇p, symmetric SPH form (Monaghan 1994)" + (" of p − p(ρ0)" if symmetric_gauge else "")
    pair_terms = []
    if symmetric and not nested:
        pair_terms.append(f"{symmetric_term}, then Eq. 20b")
    if delta is not None:
        fix = {"none": "", "fourtakas": ", less its hydrostatic part (Fourtakas et al. 2019)",
               "antuono": ", less its linear part (Antuono et al. 2010)"}[delta.correction]
        pair_terms.append(f"δ-SPH density diffusion, δ = {delta.delta:g} (Molteni & Colagrossi 2009){fix}")
    if spec.wall_force is not None:
        pair_terms.append("repulsive wall force (Section 5.1)")
    if av is not None and av.alpha > 0.0:
        pair_terms.append(f"artificial viscosity α = {av.alpha:g} between fluid particles (Monaghan 1992)")
    if av is not None and av.wall_alpha > 0.0:
        pair_terms.append(f"artificial viscosity α = {av.wall_alpha:g} between fluid and wall particles")
    pair_kernel = bool(pair_terms) and pair_terms != ["repulsive wall force (Section 5.1)"]
    if stab.stable_self_coupling:
        pair_terms.append("the difference-form ∇p's self-coupling reversed: −2 (p_i − p̂_i) G_i/ρ_i "
                          "(stable_self_coupling, docs/method.md)")
    imposed = spec.free_surface is not None and spec.free_surface.condition == "imposed"
    if imposed:
        pair_terms.append("Dρ/Dt = 0 on the free surface (ρ stays that of its pressure)")
    elif spec.free_surface is not None:
        pair_terms.append("Dρ/Dt = 0 on the free surface below ρ0 (held at ρ0)")

    gradient_writes = ("∇v", "∇p") + (("∇ρ",) if density_gradient else ())
    first_writes = gradient_writes + (("ε",) if nested else ()) + (("Dρ/Dt",) if in_gradients else ()) + \
        (("Dv/Dt",) if not (nested or symmetric) else ())
    approximation = {"fpm": "Eq. 10", "cspm": "Eq. 15", "sph": "Eq. 14"}[d.method]
    passes = [Pass("weights", f"{d.method.upper()} gradient weights of each pair", approximation,
                   ("gradient weights",) + (("W'/r",) if pair_kernel else ()), "pair", once=eulerian)]
    if direct:
        passes.append(Pass("laplacian_weights", "direct Laplacian weights of each pair", "quadratic fit",
                           ("Laplacian weights",), "pair", once=eulerian))
    eos = "Eq. 25, Tait" if spec.eos.kind == "tait" else "Eq. 26, linear"
    passes.append(Pass("pressure", "pressure from the density", eos, ("p",), "particle"))
    if stab.tensile_clamp:
        passes.append(Pass("tensile_clamp", "no tension: p ≥ p(ρ0)", "tensile clamp", ("p",), "particle"))
    if spec.free_surface is not None:
        scan = " and the umbrella scan (Marrone et al. 2010)" if spec.free_surface.scan else ""
        scan += " next to air connected to the outside" if spec.free_surface.connected_air else ""
        condition = "p = p(ρ0) half a spacing out" if imposed else \
            "p from ρ, p(ρ0) below ρ0 (the symmetric ∇p holds p = 0 outside)"
        passes.append(Pass("free_surface", f"free surface by coverage < {spec.free_surface.threshold:g}{scan}; "
                           f"{condition}", "dynamic condition" if imposed else "Colagrossi et al. 2009",
                           ("surface", "p"), "pair"))
    if walls:
        passes.append(Pass("wall_pressure", "wall-particle pressure from the fluid, hydrostatics included",
                           "Adami et al. 2012", ("p at walls",), "pair"))
    slips = {w.slip for w in spec.geometry.walls}
    if "free_slip" in slips:
        passes.append(Pass("wall_velocity", "free-slip wall velocity: the fluid's tangential part"
                           + (", and the extrapolated no-slip velocity" if "no_slip_extrapolated" in slips else ""),
                           "free slip" + (", Adami et al. 2012" if "no_slip_extrapolated" in slips else ""),
                           ("v at walls",), "pair"))
    elif "no_slip_extrapolated" in slips:
        passes.append(Pass("wall_velocity", "no-slip wall velocity 2 v_wall − the fluid's, extrapolated",
                           "Adami et al. 2012, Eqs. 22-23", ("v at walls",), "pair"))
    # Antuono's correction removes the linear part of ρ: a wall row at ρ0 under a hydrostatic column is a jump
    wall_rho_from_p = walls and density_gradient and (d.wall_density == "extrapolated" or antuono)
    walls_rho = ", walls' ρ from their pressure" if wall_rho_from_p else ""
    momentum = "" if nested or symmetric else ", 20b" if in_gradients else ", Eq. 20b"
    equations = approximation + (", Eq. 19" if nested else "") + (", Eq. 20a" if in_gradients else "") + momentum
    passes.append(Pass("gradients", "∇ of v and p" + (", strain rate" if nested else "")
                       + (", continuity" if in_gradients else "") + ("" if nested or symmetric else ", momentum")
                       + walls_rho, equations, first_writes, "pair"))
    if d.continuity == "kernel":
        passes.append(Pass("kernel_continuity", "continuity with ∇·v in the kernel form, the rate of the number "
                           "density Σ_j W_ij ΔV_j (replaces the gradients pass's Dρ/Dt)", "Eq. 20a, SPH form",
                           ("Dρ/Dt",), "pair"))
    if symmetric and nested:
        passes.append(Pass("symmetric_pressure", symmetric_term, "Monaghan 1994", ("∇p",), "pair"))
    if nested:
        share = "" if d.viscous_blend == 0.0 else f", share {1.0 - d.viscous_blend:g}"
        passes.append(Pass("nested_viscous", f"gradient of the strain rate, momentum{share}", "Eqs. 21, 20b",
                           ("∇ε", "Dv/Dt"), "pair"))
    if pair_terms:
        passes.append(Pass("pair_terms", "the fused pair terms", "see each term", ("Dρ/Dt", "Dv/Dt"), "pair",
                           terms=tuple(pair_terms)))
    if direct:
        share = "" if d.viscous_blend == 1.0 else f", share {d.viscous_blend:g}"
        passes.append(Pass("direct_viscous", f"viscous term by the direct Laplacian{share}", "(μ/ρ) ∇²v",
                           ("Dv/Dt",), "pair"))
    if stab.bulk_viscosity > 0.0:
        passes.append(Pass("bulk_viscosity", f"bulk viscosity ζ/ρ = {stab.bulk_viscosity:.3g} m²/s: (ζ/ρ) ∇(∇·v), "
                           "the divergence's gradient by the gradient weights", "Stokes 1845; damps sound",
                           ("Dv/Dt",), "pair"))
    if d.transport_velocity is not None:
        passes.append(Pass("transport_velocity", "background-pressure push of the transport velocity; artificial "
                           "stress ∇·(ρv⊗(ṽ − v))/ρ" + (" and −ρ∇·(ṽ − v)" if continuity else ""),
                           "Adami et al. 2013, Eqs. 8, 13", ("ã",) + (("Dρ/Dt",) if continuity else ()) + ("Dv/Dt",),
                           "pair"))
    if eulerian:
        passes.append(Pass("convection", "convective terms of fixed particles", "Section 2.1",
                           ("∂ρ/∂t", "∂v/∂t"), "particle"))
    if eulerian and d.upwinding > 0.0:
        passes.append(Pass("upwinding", f"upwind dissipation θ = {d.upwinding:g} of v and ρ on the reconstructed jumps",
                           "third-order upwind, docs/method.md", ("∂ρ/∂t", "∂v/∂t"), "pair"))
    after_kick = []
    if stab.particle_shifting is not None:
        tangential = stab.particle_shifting.surface == "tangential"
        whom = "every particle, along the surface at and beside it" if tangential else "the interior"
        after_kick.append(Pass("shifting", f"particle shifting A = {stab.particle_shifting.strength:g} of {whom}, "
                               "v carried by δr·∇v", "Lind et al. 2012", ("x", "v"), "pair"))
    if d.density == "summation":
        after_kick.append(Pass("summation_density", "ρ from the particles' positions, m_i Σ_j W_ij (fluid and walls, "
                               "self included), in place of the continuity equation (no Dρ/Dt is computed)",
                               "Adami et al. 2013",
                               ("ρ",), "pair"))
    if stab.density_reinitialisation is not None:
        after_kick.append(Pass("shepard", "density re-initialisation", "Shepard filter", ("ρ",), "pair",
                               every=stab.density_reinitialisation.every))
    return Plan(tuple(passes), tuple(after_kick), nested=nested, density_gradient=density_gradient,
                wall_rho_from_p=wall_rho_from_p, pair_kernel=pair_kernel,
                pair_weights=stab.stable_self_coupling, shepard_weights=stab.density_reinitialisation is not None,
                symmetric_gauge=symmetric_gauge, continuity=continuity)
