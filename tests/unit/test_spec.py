"""Case specs are data: validated up front, settings that do not apply are rejected."""

import json
import math

import pytest
from pydantic import ValidationError

from fpm_core import CaseSpec, case_size, preset, preset_names
from fpm_core.spec import Stabilisers


def test_presets_round_trip_through_json():
    for name in preset_names():
        spec = preset(name)
        again = CaseSpec.model_validate(json.loads(spec.to_json()))
        assert again == spec


def test_paper_parameters_of_the_presets():
    p = preset("poiseuille", re=0.1)
    assert p.body_force == pytest.approx((8e-4, 0.0)) and p.eos.sound_speed == pytest.approx(1e-3)
    assert p.time.dt == 1e-4 and p.discretisation.h_over_dx == 1.1
    size = case_size(p)
    assert size.particles == 20 * 40 + 2 * 20 and size.steps == 5000
    cav = preset("cavity")
    assert case_size(cav).particles == 1600 + 4 * 40 + 4  # one wall row at spacing dx, four corners
    c = preset("couette", re=0.025)
    assert c.geometry.walls[1].velocity == pytest.approx((2.5e-5, 0.0))


def test_unknown_fields_and_inapplicable_settings_are_rejected():
    tree = preset("couette").model_dump(mode="json")
    tree["fluid"]["viscosity"] = 1.0
    with pytest.raises(ValidationError, match="Extra inputs"):
        CaseSpec.model_validate(tree)
    tree = preset("couette").model_dump(mode="json")
    tree["geometry"]["walls"] = []
    with pytest.raises(ValidationError, match="no walls"):
        CaseSpec.model_validate(tree)
    tree = preset("dam_break").model_dump(mode="json")  # inviscid
    tree["discretisation"]["viscous_blend"] = 0.5
    with pytest.raises(ValidationError, match="needs ν > 0"):
        CaseSpec.model_validate(tree)
    tree = preset("dam_break").model_dump(mode="json")
    tree["discretisation"]["gradient_weight_precision"] = "float16"  # g_ij in float64 or float32 only
    with pytest.raises(ValidationError, match="gradient_weight_precision"):
        CaseSpec.model_validate(tree)


@pytest.mark.parametrize("path,value,message", [
    (("body_force",), [math.nan, 0.0], "finite"),
    (("time", "t_end"), math.inf, "finite"),  # every float of a spec, not only vectors (issue 10)
    (("wall_force", "strength"), math.inf, "finite"),
    (("eos", "sound_speed"), math.inf, "finite"),
    (("fluid", "rho0"), -1.0, "greater than 0"),
    (("geometry", "fluid", 0, "counts"), [0, 4], "greater than 0"),
    (("output", "fields"), ["density", "density"], "twice"),
    (("output", "fields"), ["vorticity"], "Input should be"),
    (("discretisation", "method"), "mps", "Input should be"),
    (("discretisation", "sph_pressure"), "symmetric", "applies to method 'sph' only"),
    (("discretisation", "upwinding"), 1.0, "Eulerian frame only"),  # the channels move their particles
    (("discretisation", "wall_density"), "extrapolated", "Eulerian frame only"),
    (("stabilisers", "particle_shifting"), {"strength": 0.0}, "greater than 0"),
])
def test_bad_values_name_the_field(path, value, message):
    tree = preset("poiseuille").model_dump(mode="json")
    node = tree
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    with pytest.raises(ValidationError, match=message):
        CaseSpec.model_validate(tree)


def test_tangential_shifting_needs_a_free_surface():
    tree = preset("taylor_green").model_dump(mode="json")
    tree["stabilisers"]["particle_shifting"]["surface"] = "tangential"
    with pytest.raises(ValidationError, match="needs free_surface"):
        CaseSpec.model_validate(tree)


@pytest.mark.parametrize("name,params,message", [
    ("dam_break", {"method": "sph"}, "SPH's own continuity equation already"),
    ("cavity", {}, "needs frame = lagrangian"),  # fixed particles do not pack
    ("cavity", {"re": 100.0, "frame": "lagrangian"}, "no continuity equation to change"),  # the summed density
])
def test_kernel_continuity_is_refused_where_it_does_not_apply(name, params, message):
    tree = preset(name, **params).model_dump(mode="json")
    tree["discretisation"]["continuity"] = "kernel"
    with pytest.raises(ValidationError, match=message):
        CaseSpec.model_validate(tree)


@pytest.mark.parametrize("name,message", [
    ("cavity", "needs frame = lagrangian"),  # the Eulerian cavity: fixed particles
    ("dam_break", "no free-surface treatment"),
    ("taylor_green", "choose one"),  # particle shifting already moves the particles off the flow
])
def test_transport_velocity_is_refused_where_it_does_not_apply(name, message):
    tree = preset(name).model_dump(mode="json")
    tree["discretisation"]["transport_velocity"] = {"background_pressure": 1.0}
    with pytest.raises(ValidationError, match=message):
        CaseSpec.model_validate(tree)


@pytest.mark.parametrize("name,changes,message", [
    ("cavity", {}, "needs frame = lagrangian"),  # the Eulerian cavity: fixed particles
    ("dam_break", {"stabilisers": {}}, "free surface's cut kernel support"),
    ("couette", {"discretisation": {"frame": "lagrangian"}, "stabilisers": {"delta_sph": {"delta": 0.1}}},
     "stabilisers.delta_sph changes"),
    ("couette", {"discretisation": {"frame": "lagrangian"}, "stabilisers": {"density_reinitialisation": {}}},
     "stabilisers.density_reinitialisation changes"),
    # the vortex's start pressure would stay with each particle (its max |v| ended 52 % off at t = 1, 32²)
    ("taylor_green", {"stabilisers": {}}, "a start pressure would stay with every particle"),
    ("taylor_green", {"stabilisers": {}, "body_force": [0.0, -9.81], "hydrostatic": True},
     "a start pressure would stay with every particle"),
])
def test_summation_density_is_refused_where_it_does_not_apply(name, changes, message):
    tree = preset(name).model_dump(mode="json")
    changes = dict(changes)
    if changes.pop("hydrostatic", False):
        tree["geometry"]["fluid"][0].update(pressure=0.0, hydrostatic=True)
    for part, values in changes.items():
        tree[part] = {**tree[part], **values} if isinstance(values, dict) and values else values
    tree["discretisation"]["density"] = "summation"
    with pytest.raises(ValidationError, match=message):
        CaseSpec.model_validate(tree)


def test_preset_rejects_unknown_names_and_parameters():
    with pytest.raises(ValueError, match="unknown preset"):
        preset("dam")
    with pytest.raises(ValueError, match="unknown: \\['reynolds'\\]"):
        preset("poiseuille", reynolds=1)


def test_stabilisers_are_off_unless_a_preset_switches_them_on():
    for name in ("poiseuille", "couette", "cavity"):
        assert preset(name).stabilisers == Stabilisers()
    off = Stabilisers()
    assert (off.delta_sph, off.artificial_viscosity, off.particle_shifting) == (None, None, None)
    assert not off.tensile_clamp
    dam = preset("dam_break")
    assert dam.stabilisers.delta_sph.delta == 0.1 and dam.stabilisers.artificial_viscosity.alpha == 0.2
    assert dam.stabilisers.tensile_clamp and dam.stabilisers.particle_shifting is None
    assert preset("dam_break", method="sph").discretisation.sph_pressure == "symmetric"


def test_free_surface_presets_share_the_hydrostatic_physics():
    still, dam = preset("still_water"), preset("dam_break")
    for spec in (still, dam):
        assert spec.stabilisers.delta_sph.correction == "fourtakas"
        assert spec.stabilisers.artificial_viscosity.wall_alpha == 0.0  # no AV between fluid and walls
        assert spec.geometry.fluid[0].hydrostatic
    assert still.geometry.fluid[0].counts == (40, 20) and still.geometry.fluid[0].size == (1.0, 0.5)
    assert dam.geometry.fluid[0].counts == (50, 50)  # the paper's square column, unchanged
    column = preset("dam_break", width=12.5, tank_length=200.0)
    assert column.geometry.fluid[0].counts == (50, 100) and column.output.measures[0].scale == 12.5
    with pytest.raises(ValueError, match="whole number of spacings"):
        preset("dam_break", width=10.0, resolution=7)
    with pytest.raises(ValueError, match="whole number of spacings"):
        preset("still_water", width=1.01)


def test_antuono_correction_needs_a_renormalised_gradient():
    tree = preset("dam_break", method="sph").model_dump(mode="json")
    tree["stabilisers"]["delta_sph"]["correction"] = "antuono"
    with pytest.raises(ValueError, match="renormalised density gradient"):
        CaseSpec.model_validate(tree)
    tree = preset("dam_break", method="fpm").model_dump(mode="json")
    tree["stabilisers"]["delta_sph"]["correction"] = "antuono"
    CaseSpec.model_validate(tree)


def test_the_reversed_self_coupling_is_refused_with_the_symmetric_sph_term():
    assert preset("dam_break", method="fpm").stabilisers.stable_self_coupling
    assert preset("still_water", method="cspm").stabilisers.stable_self_coupling
    tree = preset("dam_break", method="sph").model_dump(mode="json")
    assert not tree["stabilisers"]["stable_self_coupling"]
    tree["stabilisers"]["stable_self_coupling"] = True
    with pytest.raises(ValueError, match="symmetric SPH pressure term has none"):
        CaseSpec.model_validate(tree)


def test_connected_air_is_refused_on_a_periodic_axis():
    tree = preset("dam_break").model_dump(mode="json")
    tree["free_surface"]["connected_air"] = True
    CaseSpec.model_validate(tree)
    tree["geometry"]["periodic"] = [[-2.0, 102.0], None]
    with pytest.raises(ValueError, match="periodic axis has no outside"):
        CaseSpec.model_validate(tree)
