"""Formulas ``y = f(x)`` as people write them, evaluated safely over numpy arrays.

:func:`compile_expression` checks the text and returns ``f(x)``: a whitelisted walk over
Python's syntax tree (numbers, ``x``, ``pi``/``e``/``tau``, + - * / % ** ^, and the numpy
functions of :data:`FUNCTIONS`); anything else is refused with one line. The text is first
:func:`normalise_formula`-ed: a leading ``y =`` is optional and ``^`` is a power.
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Callable
from typing import Any

import numpy as np

from telehaptic_mj.errors import InputError

FUNCTIONS: dict[str, Callable[..., np.ndarray]] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan,
    "arcsin": np.arcsin, "arccos": np.arccos, "arctan": np.arctan,
    "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan,
    "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh,
    "exp": np.exp, "log": np.log, "log10": np.log10, "log2": np.log2,
    "sqrt": np.sqrt, "abs": np.abs, "sign": np.sign, "floor": np.floor, "ceil": np.ceil,
    "minimum": np.minimum, "maximum": np.maximum, "hypot": np.hypot, "arctan2": np.arctan2,
}
"""The functions an expression may call (numpy ufuncs, elementwise)."""
CONSTANTS = {"pi": math.pi, "e": math.e, "tau": math.tau}
VARIABLE = "x"
MAX_EXPRESSION_LENGTH = 500
MAX_NODES = 300
"""An expression of more syntax nodes than this is not a formula a teacher types."""
MAX_EXPONENT = 64.0
"""|constant exponent| above this is refused: x**1000 is a typo, and an integer power
tower (9**9**9) would make Python compute a number of millions of digits."""


_BINARY = {
    ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply,
    ast.Div: np.divide, ast.Mod: np.mod, ast.Pow: np.power,
}
_UNARY = {ast.UAdd: np.positive, ast.USub: np.negative}
_REFUSED = {
    ast.Attribute: "attribute access ('.') is not allowed",
    ast.Lambda: "lambda is not allowed",
    ast.ListComp: "comprehensions are not allowed",
    ast.SetComp: "comprehensions are not allowed",
    ast.DictComp: "comprehensions are not allowed",
    ast.GeneratorExp: "comprehensions are not allowed",
    ast.Subscript: "indexing ('[]') is not allowed",
    ast.Compare: "comparisons are not allowed",
    ast.BoolOp: "'and' / 'or' are not allowed",
    ast.IfExp: "'if ... else' is not allowed",
    ast.NamedExpr: "':=' is not allowed",
    ast.Starred: "'*' unpacking is not allowed",
}


class ExpressionError(InputError):
    """An expression is refused: the message quotes it and says why. Exit code 2."""

    def __init__(self, text: str, problem: str) -> None:
        shown = text if len(text) <= 60 else text[:57] + "..."
        super().__init__(f"expression {shown!r}: {problem}")


_LEFT_SIDE = re.compile(r"^\s*(?:y|f\s*\(\s*x\s*\))\s*=(?!=)")


def normalise_formula(text: str) -> str:
    """The formula as Python's parser reads it: a leading ``y =`` or ``f(x) =`` removed and
    ``^`` read as the power ``**`` (as calculators and textbooks write it; ``^`` is no other
    operation here). Replacing the text, not the parsed node, keeps the power's precedence:
    ``x^2+1`` is (x**2)+1, ``-x^2`` is -(x**2)."""
    return _LEFT_SIDE.sub("", text, count=1).replace("^", "**").strip()


def compile_expression(text: str) -> Callable[[np.ndarray], np.ndarray]:
    """Check ``text`` (a formula in ``x``) and return ``f(x)`` over float arrays.

    The text is first :func:`normalise_formula`-ed (``y =`` optional, ``^`` a power).
    Only these are accepted: int/float literals, the name ``x``, :data:`CONSTANTS`, the
    operators + - * / % ** and unary + -, and calls of :data:`FUNCTIONS` with positional
    arguments. A constant exponent beyond :data:`MAX_EXPONENT` is refused. Nothing is
    passed to ``eval``: the tree is walked and each node mapped to a numpy operation, so
    the text cannot reach a Python object the list does not name. Raises
    :class:`ExpressionError` (one line) on anything else.
    """
    if not isinstance(text, str) or not text.strip():
        raise ExpressionError(str(text), "is empty")
    if len(text) > MAX_EXPRESSION_LENGTH:
        raise ExpressionError(text, f"longer than {MAX_EXPRESSION_LENGTH} characters")
    formula = normalise_formula(text)
    if not formula:
        raise ExpressionError(text, "has no right-hand side (write y = a formula in x)")
    try:
        tree = ast.parse(formula, mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(text, f"not a formula ({exc.msg})") from None
    except (RecursionError, MemoryError, ValueError):
        raise ExpressionError(text, "nested too deeply") from None
    nodes = list(ast.walk(tree))
    if len(nodes) > MAX_NODES:
        raise ExpressionError(text, f"more than {MAX_NODES} terms")
    called = {id(n.func) for n in nodes if isinstance(n, ast.Call)}
    # The constructs refused outright first, so the message names them (not the call
    # that contains them).
    for node in nodes:
        for kind, why in _REFUSED.items():
            if isinstance(node, kind):
                raise ExpressionError(text, why)
    for node in nodes:
        _check_node(text, node, called)
    body = tree.body

    def f(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        with np.errstate(all="ignore"):
            y = _eval(body, x)
        return np.broadcast_to(np.asarray(y, dtype=float), x.shape).copy()

    return f


def _check_node(text: str, node: ast.AST, called: set[int]) -> None:
    """Refuse ``node`` unless the module's whitelist allows it (``called``: ids of the
    nodes that are the function of a call)."""
    if isinstance(node, (ast.Expression, ast.Load, ast.operator, ast.unaryop)):
        if isinstance(node, ast.operator) and type(node) not in _BINARY:
            raise ExpressionError(text, f"operator {type(node).__name__} is not allowed")
        if isinstance(node, ast.unaryop) and type(node) not in _UNARY:
            raise ExpressionError(text, f"operator {type(node).__name__} is not allowed")
        return
    if isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ExpressionError(text, f"only numbers are allowed, got {v!r}")
        if isinstance(v, int) and abs(v) > 10**15:
            raise ExpressionError(text, f"the number {v} is too large")
        return
    if isinstance(node, ast.Name):
        if id(node) in called:
            return  # the Call's own check names what is allowed
        if node.id in FUNCTIONS:
            raise ExpressionError(text, f"{node.id!r} is a function: call it, {node.id}(...)")
        if node.id != VARIABLE and node.id not in CONSTANTS:
            raise ExpressionError(
                text, f"unknown name {node.id!r}; use x, {', '.join(CONSTANTS)}"
            )
        return
    if isinstance(node, ast.BinOp):
        if isinstance(node.op, ast.Pow):
            p = _constant_value(node.right)
            if p is not None and not abs(p) <= MAX_EXPONENT:
                raise ExpressionError(
                    text, f"exponent {p:g} is too large (at most {MAX_EXPONENT:g} in size)"
                )
        return
    if isinstance(node, ast.UnaryOp):
        return
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            name = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
            raise ExpressionError(
                text, f"calling {name!r} is not allowed; functions: {', '.join(sorted(FUNCTIONS))}"
            )
        if node.keywords:
            raise ExpressionError(text, "keyword arguments are not allowed")
        nargs = FUNCTIONS[node.func.id].nin
        if len(node.args) != nargs:
            raise ExpressionError(
                text, f"{node.func.id} takes {nargs} argument(s), got {len(node.args)}"
            )
        return
    raise ExpressionError(text, f"{type(node).__name__} is not allowed")


def _constant_value(node: ast.AST) -> float | None:
    """The value of a subtree without ``x`` (float arithmetic: no huge integers), or None."""
    if any(isinstance(n, ast.Name) and n.id == VARIABLE for n in ast.walk(node)):
        return None
    if any(isinstance(n, ast.Call) for n in ast.walk(node)):
        return None
    with np.errstate(all="ignore"):
        return float(np.ravel(_eval(node, np.zeros(1)))[0])


def _eval(node: ast.AST, x: np.ndarray) -> Any:
    """Evaluate a checked node over ``x``; every number is a float64 (no integer powers)."""
    if isinstance(node, ast.Constant):
        return np.float64(node.value)
    if isinstance(node, ast.Name):
        return x if node.id == VARIABLE else np.float64(CONSTANTS[node.id])
    if isinstance(node, ast.BinOp):
        return _BINARY[type(node.op)](_eval(node.left, x), _eval(node.right, x))
    if isinstance(node, ast.UnaryOp):
        return _UNARY[type(node.op)](_eval(node.operand, x))
    if isinstance(node, ast.Call):
        return FUNCTIONS[node.func.id](*(_eval(a, x) for a in node.args))
    raise AssertionError(f"unchecked node {type(node).__name__}")  # _check_node refuses it
