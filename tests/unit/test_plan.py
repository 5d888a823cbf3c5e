"""The plan of passes (fpm_core/plan.py): what each preset computes, and that a term the spec does
not declare has no pass. A change in what a scene computes shows up here, in review."""

import pytest

from fpm_core.cli import main
from fpm_core.plan import compile_plan
from fpm_core.presets import preset, preset_names
from fpm_core.solver import _PASSES

EXPECTED = {
    "cavity": ("weights", "pressure", "wall_pressure", "gradients", "nested_viscous", "convection"),
    "couette": ("weights", "pressure", "wall_pressure", "gradients", "nested_viscous", "pair_terms"),
    "poiseuille": ("weights", "pressure", "wall_pressure", "gradients", "nested_viscous", "pair_terms"),
    "dam_break": ("weights", "pressure", "tensile_clamp", "free_surface", "wall_pressure", "gradients", "pair_terms"),
    "still_water": ("weights", "pressure", "tensile_clamp", "free_surface", "wall_pressure", "gradients",
                    "pair_terms"),
    "elliptical_drop": ("weights", "pressure", "free_surface", "gradients", "pair_terms"),
    "taylor_green": ("weights", "laplacian_weights", "pressure", "gradients", "direct_viscous", "shifting"),
}


@pytest.mark.parametrize("name", preset_names())
def test_each_preset_compiles_to_its_listed_passes(name):
    plan = compile_plan(preset(name))
    assert plan.keys == EXPECTED[name]
    assert all(p.key in _PASSES for p in plan.passes)  # every right-hand-side pass has an implementation


def test_the_lagrangian_cavity_above_re_1_is_adami_et_al_s_scheme():
    plan = compile_plan(preset("cavity", re=100.0, frame="lagrangian"))
    assert plan.keys == ("weights", "laplacian_weights", "pressure", "wall_pressure", "wall_velocity", "gradients",
                         "direct_viscous", "bulk_viscosity", "transport_velocity", "summation_density")
    assert "Adami et al. 2013" in plan.passes[-1].source
    sph = compile_plan(preset("cavity", re=100.0, frame="lagrangian", method="sph"))
    assert "bulk_viscosity" not in sph  # with SPH's ∇(∇·v) the 64² run stopped at 0.66 L/U
    assert plan.after_kick[-1].source == "Adami et al. 2013"  # ρ from the positions after the drift
    assert plan.passes[plan.keys.index("wall_velocity")].source == "Adami et al. 2012, Eqs. 22-23"
    # the summed density replaces the continuity equation: no pass forms Dρ/Dt
    assert not plan.continuity and not any("Dρ/Dt" in p.writes for p in plan.passes)
    assert compile_plan(preset("cavity", re=100.0)).continuity  # the Eulerian frame keeps Eq. 20a
    paper = compile_plan(preset("cavity", frame="lagrangian"))  # Re 1: the paper's frame, no transport velocity
    assert paper.keys == ("weights", "pressure", "wall_pressure", "gradients", "nested_viscous", "pair_terms")


def test_the_eulerian_cavity_computes_its_weights_once():
    plan = compile_plan(preset("cavity"))
    assert [p.key for p in plan.passes if p.once] == ["weights"]
    assert plan.pair_loops() == 3  # wall pressure, gradients, nested viscous


def _dam_break(**changes):
    tree = preset("dam_break", resolution=10).model_dump(mode="json")
    for path, value in changes.items():
        *parents, last = path.split(".")
        node = tree
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        node[last] = value
    return type(preset("dam_break")).model_validate(tree)


def test_terms_a_scene_does_not_declare_have_no_pass():
    bare = _dam_break(**{"stabilisers.delta_sph": None, "stabilisers.artificial_viscosity": None,
                         "stabilisers.tensile_clamp": False, "wall_force": None,
                         "stabilisers.stable_self_coupling": False})
    plan = compile_plan(bare)
    assert "tensile_clamp" not in plan
    terms = plan.passes[plan.keys.index("pair_terms")].terms
    assert len(terms) == 1 and "free surface" in terms[0]  # only Dρ/Dt = 0 at the surface is left
    assert not plan.pair_kernel and not plan.pair_weights  # so no W'/r or W ΔV per pair is kept


def test_declared_terms_appear_with_their_options():
    spec = _dam_break(**{"geometry.walls.0.slip": "free_slip", "stabilisers.delta_sph.correction": "antuono",
                         "stabilisers.artificial_viscosity.wall_alpha": 0.05, "fluid.nu": 1e-3})
    plan = compile_plan(spec)
    assert "wall_velocity" in plan and "nested_viscous" in plan
    assert plan.density_gradient and plan.nested
    text = plan.describe()
    assert "Antuono" in text and "α = 0.05 between fluid and wall particles" in text
    assert "∇ρ" in plan.passes[plan.keys.index("gradients")].writes
    # Antuono's correction takes the walls' ρ from their pressure (a row at ρ0 is a jump under a hydrostatic column)
    assert plan.wall_rho_from_p and "walls' ρ from their pressure" in plan.passes[plan.keys.index("gradients")].computes
    assert "bulk_viscosity" not in plan
    damped = compile_plan(_dam_break(**{"stabilisers.bulk_viscosity": 2e-5}))
    assert damped.keys.index("bulk_viscosity") > damped.keys.index("gradients")  # it takes the pass's ∇v
    assert "ζ/ρ = 2e-05 m²/s" in damped.describe()


def test_the_kernel_continuity_replaces_the_gradients_pass_s_density_rate():
    plan = compile_plan(_dam_break(**{"discretisation.continuity": "kernel"}))
    keys = plan.keys
    assert keys.index("gradients") < keys.index("kernel_continuity") < keys.index("pair_terms")  # δ-SPH added after it
    assert plan.passes[keys.index("kernel_continuity")].writes == ("Dρ/Dt",)
    gradients = plan.passes[keys.index("gradients")]  # which no longer forms Eq. 20a
    assert "Dρ/Dt" not in gradients.writes and "continuity" not in gradients.computes and "20a" not in gradients.source
    assert "kernel_continuity" in _PASSES


def test_fpmflow_explain_prints_the_plan_of_a_preset(capsys):
    assert main(["explain", "dam_break", "--set", "resolution=10"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("dam_break: FPM, lagrangian frame,")
    for key in EXPECTED["dam_break"]:
        assert f". {key} " in out
    assert "pair loop(s) per step" in out


def test_fpmflow_explain_profile_times_every_pass(capsys):
    assert main(["explain", "poiseuille", "--set", "resolution=10", "--profile", "3"]) == 0
    out = capsys.readouterr().out.split("profile:")[1]
    for key in EXPECTED["poiseuille"] + ("(the rest)",):
        assert f"  {key} " in out
    shares = [float(line.split()[-2]) for line in out.splitlines()[1:] if line.strip()]
    assert abs(sum(shares) - 100.0) < 0.5  # the passes and the rest make up the whole step


def test_the_cavity_above_re_100_adds_upwinding_and_the_walls_density():
    plan = compile_plan(preset("cavity", re=400, resolution=16))
    assert plan.keys[-2:] == ("convection", "upwinding")
    assert "walls' ρ from their pressure" in plan.passes[plan.keys.index("gradients")].computes


def test_the_implicit_free_surface_is_described_as_such():
    spec = _dam_break(**{"discretisation.method": "sph", "discretisation.sph_pressure": "symmetric",
                         "stabilisers.stable_self_coupling": False, "free_surface.condition": "implicit"})
    plan = compile_plan(spec)
    surface = plan.passes[plan.keys.index("free_surface")]
    assert "p from ρ" in surface.computes and surface.source == "Colagrossi et al. 2009"
    terms = plan.passes[plan.keys.index("pair_terms")].terms
    assert terms[-1] == "Dρ/Dt = 0 on the free surface below ρ0 (held at ρ0)"
