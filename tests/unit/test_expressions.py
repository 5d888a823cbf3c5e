"""The initial-field expression evaluator (fpm_core.expressions) and its use in specs."""

import math

import numpy as np
import pytest
from pydantic import ValidationError

from fpm_core.expressions import ExpressionError, evaluate, parse
from fpm_core.presets import preset
from fpm_core.spec import CaseSpec, FluidBlock

X = np.array([[0.0, 0.0], [0.25, 0.5], [-1.0, 2.0], [0.1, -0.3]])


@pytest.mark.parametrize("expression, expected", [
    ("-100*x", lambda x, y: -100 * x),
    ("100*y", lambda x, y: 100 * y),
    ("-sin(2*pi*x)*cos(2*pi*y)", lambda x, y: -np.sin(2 * np.pi * x) * np.cos(2 * np.pi * y)),
    ("exp(-x**2) + sqrt(abs(y)) - tanh(x/2)", lambda x, y: np.exp(-x**2) + np.sqrt(np.abs(y)) - np.tanh(x / 2)),
    ("2**-1 * e + -x", lambda x, y: 0.5 * math.e - x),
    ("arctan2(y, x) + maximum(x, y)", lambda x, y: np.arctan2(y, x) + np.maximum(x, y)),
    ("1.5e-3", lambda x, y: np.full_like(x, 1.5e-3)),
    ("x*t0 + 1", lambda x, y: np.ones_like(x)),
])
def test_evaluates_like_numpy(expression, expected):
    np.testing.assert_allclose(evaluate(expression, X), expected(X[:, 0], X[:, 1]), rtol=1e-14, atol=1e-15)


def test_a_number_is_a_uniform_field():
    np.testing.assert_array_equal(evaluate(2.5, X), np.full(len(X), 2.5))


@pytest.mark.parametrize("expression, token", [
    ("__import__('os').system('ls')", "__import__"),
    ("x.__class__", "x.__class__"),
    ("z + 1", "z"),
    ("open(x)", "open"),
    ("sin(x, y)", "sin(x, y)"),
    ("sin(x=1)", "sin(x=1)"),
    ("x if y else 1", "x if y else 1"),
    ("[x, y]", "[x, y]"),
    ("x // 2", "x // 2"),
    ("x % 2", "x % 2"),
    ("x < y", "x < y"),
    ("lambda: 1", "lambda: 1"),
    ("'a'", "'a'"),
    ("True + x", "True"),
    ("1j * x", "1j"),
    ("x +", ""),
])
def test_rejects_and_names_the_token(expression, token):
    with pytest.raises(ExpressionError) as err:
        parse(expression)
    assert token in err.value.token or (token == "" and err.value.token), (err.value.token, str(err.value))
    assert repr(expression) in str(err.value) or len(expression) > 40


def test_bounded_length_and_depth():
    with pytest.raises(ExpressionError, match="longer than"):
        parse("x+" * 200 + "1")
    with pytest.raises(ExpressionError, match="nested deeper"):
        parse("(" * 40 + "x" + ")" * 40 + "+" + "-" * 40 + "x")


def test_non_finite_values_are_refused_where_they_occur():
    with pytest.raises(ValueError, match=r"not finite at x = \(0, 0\)"):
        evaluate("log(x)", X)
    with pytest.raises(ValueError, match="not finite"):  # floats overflow at once: no big-integer stall
        evaluate("10**10**10 * x", X)


def test_a_spec_with_a_bad_expression_names_the_field_and_the_token():
    base = preset("cavity", resolution=8).model_dump(mode="json")
    base["geometry"]["fluid"][0]["velocity"] = ["-100*x", "os.system(1)"]
    with pytest.raises(ValidationError) as err:
        CaseSpec.model_validate(base)
    (e,) = err.value.errors()
    assert e["loc"][:6] == ("geometry", "fluid", 0, "block", "velocity", 1), e["loc"]
    assert "unknown name (allowed: x, y, t0, pi, e): 'os'" in e["msg"], e["msg"]


def test_expressions_set_the_initial_velocity_and_pressure():
    from fpm_core.scene import build_scene

    spec = preset("cavity", resolution=8)
    block = spec.geometry.fluid[0].model_copy(update={"velocity": ("-100*x", "100*y"), "pressure": "3*x + y"})
    spec = spec.model_copy(update={"geometry": spec.geometry.model_copy(update={"fluid": [block]})})
    scene = build_scene(spec)
    x = scene.x[: scene.fluid_count]
    np.testing.assert_allclose(scene.v[: scene.fluid_count], np.column_stack([-100 * x[:, 0], 100 * x[:, 1]]))
    np.testing.assert_allclose(scene.pressure, 3 * x[:, 0] + x[:, 1])


def test_hydrostatic_and_pressure_exclude_each_other():
    with pytest.raises(ValidationError, match="not both"):
        FluidBlock(origin=(0, 0), size=(1, 1), counts=(4, 4), hydrostatic=True, pressure="1000*y")
