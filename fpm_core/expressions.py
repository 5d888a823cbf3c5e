"""Initial fields as data: safe arithmetic expressions of x, y (SI units), vectorised with NumPy.

A small whitelisted ``ast`` evaluator rather than numexpr: the grammar needed (numbers, + − * /
**, unary signs, a dozen functions, pi and e, the names x, y, t0) is a few dozen lines, each
rejected construct gets a message naming the token, and no new dependency is needed. Python's
``eval`` never sees the input: the string is parsed with ``ast.parse(mode="eval")`` and the
tree is walked here, node by node, against the whitelist.
"""

from __future__ import annotations

import ast
import math
from typing import Callable

import numpy as np

MAX_LENGTH = 300
"""Characters in one expression."""
MAX_DEPTH = 30
"""Nesting depth of the syntax tree."""

FUNCTIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "arcsin": np.arcsin, "arccos": np.arccos, "arctan": np.arctan,
    "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp, "log": np.log, "sqrt": np.sqrt,
    "abs": np.abs,
}
TWO_ARGUMENT_FUNCTIONS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "arctan2": np.arctan2, "minimum": np.minimum, "maximum": np.maximum,
}
CONSTANTS = {"pi": math.pi, "e": math.e}
VARIABLES = ("x", "y", "t0")
"""x, y: particle position (m); t0: the start time (s), 0 for a fresh run."""

_OPERATORS = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide, ast.Pow: np.power}
_UNARY = {ast.UAdd: np.positive, ast.USub: np.negative}


class ExpressionError(ValueError):
    """An expression outside the whitelist; ``token`` is the offending piece of it."""

    def __init__(self, expression: str, token: str, reason: str):
        self.token = token
        super().__init__(f"{reason}: {token!r} in {expression!r}")


def _token(node: ast.AST, source: str) -> str:
    return ast.get_source_segment(source, node) or type(node).__name__


def _depth(node: ast.AST) -> int:
    children = list(ast.iter_child_nodes(node))
    return 1 + (max(map(_depth, children)) if children else 0)


def parse(expression: str) -> ast.Expression:
    """The checked syntax tree of ``expression``; ExpressionError names the first bad token."""
    if len(expression) > MAX_LENGTH:
        raise ExpressionError(expression[:40] + "...", expression[:40], f"longer than {MAX_LENGTH} characters")
    try:
        tree = ast.parse(expression, mode="eval")
    except SyntaxError as exc:
        bad = expression[exc.offset - 1:exc.offset] if exc.offset and exc.offset <= len(expression) else expression
        raise ExpressionError(expression, bad or expression, "not an arithmetic expression") from None
    if _depth(tree) > MAX_DEPTH:
        raise ExpressionError(expression, expression[:40], f"nested deeper than {MAX_DEPTH}")
    _check(tree.body, expression)
    return tree


def _check(node: ast.AST, source: str) -> None:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise ExpressionError(source, _token(node, source), "only real numbers are allowed")
        if not math.isfinite(node.value):
            raise ExpressionError(source, _token(node, source), "not a finite number")
    elif isinstance(node, ast.Name):
        if node.id not in VARIABLES and node.id not in CONSTANTS:
            raise ExpressionError(source, node.id, f"unknown name (allowed: {', '.join(VARIABLES + tuple(CONSTANTS))})")
    elif isinstance(node, ast.BinOp):
        if type(node.op) not in _OPERATORS:
            raise ExpressionError(source, _token(node, source), "operator not allowed (use + - * / **)")
        _check(node.left, source)
        _check(node.right, source)
    elif isinstance(node, ast.UnaryOp):
        if type(node.op) not in _UNARY:
            raise ExpressionError(source, _token(node, source), "operator not allowed")
        _check(node.operand, source)
    elif isinstance(node, ast.Attribute):
        _check(node.value, source)  # name the leftmost bad token: __import__ in __import__('os').getcwd
        raise ExpressionError(source, _token(node, source), "attribute access not allowed")
    elif isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name):
            _check(node.func, source)
            raise ExpressionError(source, _token(node.func, source), "unknown function")
        name = node.func.id
        arity = 1 if name in FUNCTIONS else 2 if name in TWO_ARGUMENT_FUNCTIONS else None
        if arity is None:
            raise ExpressionError(source, name, "unknown function")
        if node.keywords or len(node.args) != arity:
            raise ExpressionError(source, _token(node, source), f"{name} takes {arity} argument(s)")
        for arg in node.args:
            _check(arg, source)
    else:
        raise ExpressionError(source, _token(node, source), "not allowed in an expression")


def _evaluate(node: ast.AST, names: dict[str, np.ndarray | float]):
    """The value of a checked tree; numbers are floats, so 10**10**10 overflows to inf, it never stalls."""
    if isinstance(node, ast.Constant):
        return float(node.value)
    if isinstance(node, ast.Name):
        return names[node.id] if node.id in names else CONSTANTS[node.id]
    if isinstance(node, ast.BinOp):
        return _OPERATORS[type(node.op)](_evaluate(node.left, names), _evaluate(node.right, names))
    if isinstance(node, ast.UnaryOp):
        return _UNARY[type(node.op)](_evaluate(node.operand, names))
    name = node.func.id  # a Call: _check let only whitelisted names through
    args = [_evaluate(a, names) for a in node.args]
    return (FUNCTIONS.get(name) or TWO_ARGUMENT_FUNCTIONS[name])(*args)


def evaluate(expression: str | float, x: np.ndarray, t0: float = 0.0) -> np.ndarray:
    """The field ``expression`` (a number or a checked expression) at positions x (N, 2), m.

    Raises ValueError if the result is not finite at some particle (e.g. log(0), 1/x at x = 0).
    """
    if not isinstance(expression, str):
        return np.full(len(x), float(expression))
    tree = parse(expression)
    with np.errstate(all="ignore"):
        value = _evaluate(tree.body, {"x": x[:, 0], "y": x[:, 1], "t0": float(t0)})
    value = np.broadcast_to(np.asarray(value, dtype=float), (len(x),)).copy()
    bad = ~np.isfinite(value)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{expression!r} is not finite at x = ({x[i, 0]:.6g}, {x[i, 1]:.6g}) m")
    return value


def checked(expression: str) -> str:
    """Pydantic validator: the expression itself if it passes :func:`parse`."""
    parse(expression)
    return expression
