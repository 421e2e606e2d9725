"""Safe evaluation of user expressions of x, y, z, t on numpy arrays.

Scenes give boundary profiles and prescribed motions as text, e.g.
``"4*1.5*y*(0.41 - y)/0.41**2"`` or ``"where(t < 1, sin(pi*t), 0)"``.  The text is
parsed with :mod:`ast` and only a whitelist of nodes is accepted: numbers, the
arithmetic operators ``+ - * / ** %``, unary signs, comparisons, the names
``x y z t pi e`` and the functions in :data:`FUNCTIONS`.  Nothing is ever passed to
``eval``: the checked tree is interpreted node by node on numpy arrays.  Anything else
raises :class:`fdfem.scene.config.ConfigError` with a one-line message that names the
expression.
"""
from __future__ import annotations

import ast
import math
import operator
import typing

import numpy as np

from fdfem.scene.config import ConfigError

__all__ = ["FUNCTIONS", "NAMES", "ScalarExpression", "VectorExpression",
           "scalar_expression", "vector_expression"]

Expr = typing.Union[str, float, int]

#: functions callable from an expression (elementwise on arrays)
FUNCTIONS: dict[str, typing.Callable[..., typing.Any]] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
    "sqrt": np.sqrt, "abs": np.abs, "tanh": np.tanh, "sinh": np.sinh, "cosh": np.cosh,
    "arcsin": np.arcsin, "arccos": np.arccos, "arctan": np.arctan, "arctan2": np.arctan2,
    "floor": np.floor, "ceil": np.ceil, "sign": np.sign, "where": np.where,
    "min": lambda *a: _reduce(np.minimum, a), "max": lambda *a: _reduce(np.maximum, a),
}
#: the variables an expression may use, and the constants
VARIABLES = ("x", "y", "z", "t")
CONSTANTS = {"pi": math.pi, "e": math.e}
_LARGEST_INT = int(np.finfo(np.float64).max)     # a larger integer literal has no float
_SHORT = 200                                     # characters of an expression in a message
NAMES = VARIABLES + tuple(CONSTANTS)

_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.Pow: operator.pow, ast.Mod: operator.mod}
_UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg}
_COMPARE = {ast.Lt: operator.lt, ast.LtE: operator.le, ast.Gt: operator.gt,
            ast.GtE: operator.ge, ast.Eq: operator.eq, ast.NotEq: operator.ne}
_ARITY = {"arctan2": (2, 2), "where": (3, 3), "min": (2, 99), "max": (2, 99)}


def _short(value: typing.Any) -> str:
    """``repr(value)``, cut to :data:`_SHORT` characters: an error message stays one
    readable line however long the input."""
    text = repr(value)
    return text if len(text) <= _SHORT else text[:_SHORT - 5] + "...'"


def _reduce(fn, args):
    out = args[0]
    for a in args[1:]:
        out = fn(out, a)
    return out


class ScalarExpression:
    """One checked expression; ``f(x, t)`` evaluates it on points x of shape (3, n)."""

    def __init__(self, text: Expr, where: str = "expression") -> None:
        self.text = str(text)
        self.where = where
        if isinstance(text, bool) or not isinstance(text, (str, int, float)):
            raise ConfigError(f"{where} = {_short(text)} must be a number or an expression string")
        if isinstance(text, (int, float)):
            self._tree: ast.AST = ast.Constant(text)
        else:
            try:
                self._tree = ast.parse(text.strip(), mode="eval").body
            except (SyntaxError, ValueError, RecursionError, MemoryError):
                # MemoryError/RecursionError: the parser's answer to very deep nesting
                raise ConfigError(f"{where} = {_short(text)} is not a valid expression") from None
        self.names: set[str] = set()
        try:
            self._check(self._tree)
        except RecursionError:
            raise ConfigError(f"{where} = {_short(text)} is nested too deeply") from None
        #: True if the expression uses none of x, y, z, t
        self.is_constant = not (self.names & set(VARIABLES))
        #: True if the expression uses t (a boundary value that must be updated each step)
        self.depends_on_time = "t" in self.names
        if self.is_constant:
            self._constant_value = float(np.asarray(self._value(np.zeros((3, 1)), 0.0)).ravel()[0])
            if not math.isfinite(self._constant_value):
                raise ConfigError(f"{where} = {_short(text)} is not finite "
                                  f"(= {self._constant_value})")

    def _fail(self, what: str) -> typing.NoReturn:
        raise ConfigError(f"{self.where} = {_short(self.text)}: {what}; allowed: numbers, + - * / ** %, "
                          f"comparisons, names {', '.join(NAMES)}, functions "
                          + ", ".join(sorted(FUNCTIONS)))

    def _check(self, node: ast.AST) -> None:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                self._fail(f"the constant {_short(node.value)} is not a number")
            if isinstance(node.value, int) and abs(node.value) > _LARGEST_INT:
                raise ConfigError(f"{self.where} = {_short(self.text)}: the number "
                                  f"{_short(node.value)} is beyond the floating-point range")
        elif isinstance(node, ast.Name):
            if node.id not in NAMES:
                self._fail(f"unknown name '{node.id}'")
            self.names.add(node.id)
        elif isinstance(node, ast.BinOp):
            if type(node.op) not in _BINARY:
                self._fail(f"operator {type(node.op).__name__} is not allowed")
            self._check(node.left)
            self._check(node.right)
        elif isinstance(node, ast.UnaryOp):
            if type(node.op) not in _UNARY:
                self._fail(f"operator {type(node.op).__name__} is not allowed")
            self._check(node.operand)
        elif isinstance(node, ast.Compare):
            if any(type(op) not in _COMPARE for op in node.ops):
                self._fail("only < <= > >= == != comparisons are allowed")
            self._check(node.left)
            for c in node.comparators:
                self._check(c)
        elif isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                name = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
                self._fail(f"unknown function '{name}'")
            if node.keywords:
                self._fail("keyword arguments are not allowed")
            lo, hi = _ARITY.get(node.func.id, (1, 1))
            if not lo <= len(node.args) <= hi:
                self._fail(f"{node.func.id}() takes {lo if lo == hi else f'{lo} or more'} "
                           f"argument{'s' if hi > 1 else ''}, got {len(node.args)}")
            for a in node.args:
                self._check(a)
        else:
            self._fail(f"'{type(node).__name__}' is not allowed")

    def _value(self, x: np.ndarray, t: float) -> typing.Any:
        # numbers are numpy float64 (not Python floats, whose ** raises OverflowError):
        # an overflow gives inf, which the callers refuse as "not finite"
        env = {"x": x[0], "y": x[1], "z": x[2], "t": np.float64(t), **CONSTANTS}

        def ev(node: ast.AST) -> typing.Any:
            if isinstance(node, ast.Constant):
                return np.float64(node.value)
            if isinstance(node, ast.Name):
                return env[node.id]
            if isinstance(node, ast.BinOp):
                return _BINARY[type(node.op)](ev(node.left), ev(node.right))
            if isinstance(node, ast.UnaryOp):
                return _UNARY[type(node.op)](ev(node.operand))
            if isinstance(node, ast.Compare):
                left, result = ev(node.left), True
                for op, comp in zip(node.ops, node.comparators):
                    right = ev(comp)
                    result = np.logical_and(result, _COMPARE[type(op)](left, right))
                    left = right
                return result
            assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            return FUNCTIONS[node.func.id](*[ev(a) for a in node.args])

        with np.errstate(all="ignore"):
            try:
                return ev(self._tree)
            except RecursionError:
                raise ConfigError(f"{self.where} = {_short(self.text)} is nested too deeply") from None

    def __call__(self, x: np.ndarray, t: float = 0.0) -> np.ndarray:
        """Values at points ``x`` (shape (3, n) or (gdim, n)) and time ``t``: shape (n,)."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2:
            raise ValueError("points must have shape (3, n)")
        if x.shape[0] < 3:
            x = np.vstack([x, np.zeros((3 - x.shape[0], x.shape[1]))])
        n = x.shape[1]
        if self.is_constant:
            return np.full(n, self._constant_value)
        value = np.broadcast_to(np.asarray(self._value(x, t), dtype=np.float64), (n,)).copy()
        if not np.all(np.isfinite(value)):
            raise ConfigError(f"{self.where} = {_short(self.text)} is not finite at some points "
                              f"(t = {t:g})")
        return value

    def value_at(self, t: float) -> float:
        """The value of an expression of t alone (e.g. a prescribed speed)."""
        if self.names & {"x", "y", "z"}:
            raise ConfigError(f"{self.where} = {_short(self.text)} may only depend on t here")
        return float(self(np.zeros((3, 1)), t)[0])


class VectorExpression:
    """Components of a vector field for ``Function.interpolate``: ``f(x)`` with x of shape
    (3, n) returns (gdim, n) at the current time ``self.t`` (settable)."""

    def __init__(self, components: typing.Sequence[Expr], gdim: int,
                 where: str = "velocity", t: float = 0.0) -> None:
        if not isinstance(components, (list, tuple)):
            raise ConfigError(f"{where} = {_short(components)} must be a list of {gdim} components")
        comps = [ScalarExpression(c, f"{where}[{i}]") for i, c in enumerate(components)]
        extra = comps[gdim:]
        if len(comps) < gdim or any(not (c.is_constant and c._constant_value == 0.0)
                                    for c in extra):
            raise ConfigError(f"{where} has {len(comps)} components; a {gdim}D field needs "
                              f"{gdim} (extra components must be 0)")
        self.components = comps[:gdim]
        self.gdim = gdim
        self.t = float(t)
        self.where = where

    @property
    def depends_on_time(self) -> bool:
        return any(c.depends_on_time for c in self.components)

    @property
    def is_constant(self) -> bool:
        return all(c.is_constant for c in self.components)

    @property
    def depends_on_space(self) -> bool:
        return any(c.names & {"x", "y", "z"} for c in self.components)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.vstack([c(x, self.t) for c in self.components])


def scalar_expression(text: Expr, where: str = "expression") -> ScalarExpression:
    """A checked scalar expression of x, y, z, t."""
    return ScalarExpression(text, where)


def vector_expression(components: typing.Sequence[Expr], gdim: int,
                      where: str = "velocity") -> VectorExpression:
    """A checked vector expression with ``gdim`` components, usable by
    ``Function.interpolate``; set ``.t`` before interpolating a time-dependent field."""
    return VectorExpression(components, gdim, where)
