"""Safe time expressions for scenario references and disturbances.

Scenario files give references and disturbances as text in the time ``t``,
for example ``"5*sin(4*t)*cos(3*t)"``. This module turns such text into an
:class:`Expression` that evaluates vectorised with NumPy and whose time
derivatives come from the same parse by symbolic differentiation.

The text is never handed to :func:`eval`, :func:`exec`,
:func:`sympy.sympify` or :func:`sympy.parse_expr`. It is parsed with
``ast.parse(text, mode="eval")`` and the tree is walked against a whitelist;
the accepted nodes are converted into SymPy objects one by one. Only that
validated SymPy tree reaches :func:`sympy.lambdify`, whose generated source
therefore contains nothing but whitelisted NumPy calls, numbers and ``t``.

Grammar
-------
- numbers (``2``, ``0.5``, ``1e-3``), the time ``t``, the constants ``pi``
  and ``e``;
- unary ``+`` and ``-``, binary ``+ - * / **`` and parentheses;
- calls with positional arguments only: ``sin cos tan asin acos atan sinh
  cosh tanh exp log sqrt abs sign step sat`` (one argument) and ``atan2 min
  max`` (two arguments).

``step(x)`` is the Heaviside step with ``step(0) = 1``, ``sat(x)`` clips to
``[-1, 1]`` and ``sign(0) = 0``. Their jumps are not differentiated: the
derivative of ``step`` and ``sign`` is taken as 0, and the derivatives of
``abs``, ``min``, ``max`` and ``sat`` are the one-sided slopes (``sign``,
``step``), so no Dirac impulses appear.

Number literals become 53-bit SymPy floats, so SymPy never does exact
big-integer arithmetic (``9**9**9`` costs microseconds), and every constant
subexpression is checked to be a finite real number as soon as it is built,
which also stops towers such as ``10**10**10**10`` at the first overflow.
"""

from __future__ import annotations

import ast
import cmath
import functools
import operator
from collections.abc import Mapping

import numpy as np
import sympy
from sympy.printing.str import StrPrinter

__all__ = ["Expression", "ExpressionError", "parse_channels"]

MAX_LENGTH = 1000  # characters
MAX_DEPTH = 50  # levels of syntax-tree or parenthesis nesting
_TOO_DEEP = f"the expression is nested too deeply (more than {MAX_DEPTH} levels)"

# Declared real so that SymPy differentiates abs, atan2 and friends without
# introducing re()/im() terms.
_T = sympy.Symbol("t", real=True)


class ExpressionError(ValueError):
    """A scenario expression was rejected.

    Parameters
    ----------
    message : str
        Full message naming the field, the offending text and what was
        expected.
    field : str
        Dotted name of the scenario field, e.g. ``"reference.z"``.
    text : str
        The rejected text (``repr`` of the value when it was not a string).
    """

    def __init__(self, message: str, field: str, text: str) -> None:
        # All three go into args so that the exception pickles (Dask
        # re-raises worker exceptions on the client).
        super().__init__(message, field, text)
        self.field = field
        self.text = text

    def __str__(self) -> str:
        return self.args[0]


# --------------------------------------------------------------------------
# Non-smooth functions. SymPy's own Abs/sign/Heaviside differentiate into
# DiracDelta, which NumPy cannot evaluate, so these small classes carry their
# own derivative rules and NumPy spelling instead.
# --------------------------------------------------------------------------


class _Piecewise(sympy.Function):
    """Base for whitelisted non-smooth functions.

    Subclasses set ``dsl_name`` (printed in texts, re-parseable),
    ``numpy_name`` and ``numpy_extra`` (trailing NumPy arguments), and
    implement ``_value`` (numeric arguments as floats -> SymPy result).
    """

    dsl_name = ""
    numpy_name = ""
    numpy_extra = ""

    @classmethod
    def eval(cls, *args):
        # Arguments reaching here are real: constants are checked as they are built.
        if all(arg.is_number for arg in args):
            return cls._value(args, [float(arg) for arg in args])
        return None

    def _sympystr(self, printer):
        return f"{self.dsl_name}({', '.join(printer._print(a) for a in self.args)})"

    def _numpycode(self, printer):
        args = ", ".join(printer._print(a) for a in self.args)
        return f"{printer._module_format(self.numpy_name)}({args}{self.numpy_extra})"


class _Abs(_Piecewise):
    nargs = 1
    dsl_name, numpy_name = "abs", "numpy.abs"

    @classmethod
    def _value(cls, args, values):
        return args[0] if values[0] >= 0 else -args[0]

    def fdiff(self, argindex=1):
        return _Sign(self.args[0])


class _Sign(_Piecewise):
    nargs = 1
    dsl_name, numpy_name = "sign", "numpy.sign"

    @classmethod
    def _value(cls, args, values):
        return sympy.Integer(int(np.sign(values[0])))

    def fdiff(self, argindex=1):
        return sympy.S.Zero


class _Step(_Piecewise):
    nargs = 1
    dsl_name, numpy_name, numpy_extra = "step", "numpy.heaviside", ", 1.0"

    @classmethod
    def _value(cls, args, values):
        return sympy.S.One if values[0] >= 0 else sympy.S.Zero

    def fdiff(self, argindex=1):
        return sympy.S.Zero


class _Sat(_Piecewise):
    nargs = 1
    dsl_name, numpy_name, numpy_extra = "sat", "numpy.clip", ", -1.0, 1.0"

    @classmethod
    def _value(cls, args, values):
        return args[0] if abs(values[0]) <= 1 else sympy.Integer(int(np.sign(values[0])))

    def fdiff(self, argindex=1):
        return _Step(1 - _Abs(self.args[0]))


class _Min(_Piecewise):
    nargs = 2
    dsl_name, numpy_name = "min", "numpy.minimum"

    @classmethod
    def _value(cls, args, values):
        return args[0] if values[0] <= values[1] else args[1]

    def fdiff(self, argindex=1):
        a, b = self.args
        # Exactly one branch is active, also at a tie (a is chosen).
        return _Step(b - a) if argindex == 1 else 1 - _Step(b - a)


class _Max(_Piecewise):
    nargs = 2
    dsl_name, numpy_name = "max", "numpy.maximum"

    @classmethod
    def _value(cls, args, values):
        return args[0] if values[0] >= values[1] else args[1]

    def fdiff(self, argindex=1):
        a, b = self.args
        return _Step(a - b) if argindex == 1 else 1 - _Step(a - b)


# name -> (number of positional arguments, SymPy constructor)
_FUNCTIONS = {
    "sin": (1, sympy.sin),
    "cos": (1, sympy.cos),
    "tan": (1, sympy.tan),
    "asin": (1, sympy.asin),
    "acos": (1, sympy.acos),
    "atan": (1, sympy.atan),
    "atan2": (2, sympy.atan2),
    "sinh": (1, sympy.sinh),
    "cosh": (1, sympy.cosh),
    "tanh": (1, sympy.tanh),
    "exp": (1, sympy.exp),
    "log": (1, sympy.log),
    "sqrt": (1, sympy.sqrt),
    "abs": (1, _Abs),
    "sign": (1, _Sign),
    "step": (1, _Step),
    "sat": (1, _Sat),
    "min": (2, _Min),
    "max": (2, _Max),
}
_NAMES = {"t": _T, "pi": sympy.pi, "e": sympy.E}
_BINARY = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg}
_OPERATOR_SYMBOLS = {
    ast.FloorDiv: "//",
    ast.Mod: "%",
    ast.MatMult: "@",
    ast.LShift: "<<",
    ast.RShift: ">>",
    ast.BitOr: "|",
    ast.BitXor: "^",
    ast.BitAnd: "&",
    ast.Invert: "~",
    ast.Not: "not",
}
_NODE_NAMES = {
    ast.Attribute: "attribute access",
    ast.Subscript: "subscripting",
    ast.List: "a list",
    ast.Tuple: "a tuple",
    ast.Set: "a set",
    ast.Dict: "a dict",
    ast.Lambda: "a lambda",
    ast.IfExp: "a conditional expression",
    ast.Compare: "a comparison",
    ast.BoolOp: "a boolean operator",
    ast.JoinedStr: "an f-string",
    ast.ListComp: "a comprehension",
    ast.SetComp: "a comprehension",
    ast.DictComp: "a comprehension",
    ast.GeneratorExp: "a generator expression",
    ast.NamedExpr: "an assignment expression",
    ast.Starred: "a starred argument",
}
_EXPECTED = (
    "expected an expression in t using + - * / ** and "
    + ", ".join(_FUNCTIONS)
    + " (numbers, t, pi, e)"
)


def _quote(text: str) -> str:
    """Quote ``text`` for a message, shortening very long texts."""
    if len(text) <= 80:
        return repr(text)
    return f"{text[:60]!r}... ({len(text)} characters)"


def _error(field: str, text: str, reason: str) -> ExpressionError:
    return ExpressionError(f"{field} = {_quote(text)}: {reason}; {_EXPECTED}", field, text)


def _paren_depth(text: str) -> int:
    depth = deepest = 0
    for char in text:
        if char in "([{":
            depth += 1
            deepest = max(deepest, depth)
        elif char in ")]}":
            depth -= 1
    return deepest


class _Converter:
    """Walk a parsed tree and build the SymPy expression, rejecting the rest."""

    def __init__(self, source: str, text: str, field: str) -> None:
        self.source = source  # the stripped text the tree positions refer to
        self.text = text
        self.field = field

    def fail(self, reason: str) -> ExpressionError:
        return _error(self.field, self.text, reason)

    def segment(self, node: ast.AST) -> str:
        return _quote(ast.get_source_segment(self.source, node))

    def reject(self, node: ast.AST) -> ExpressionError:
        kind = _NODE_NAMES.get(type(node), f"{type(node).__name__} syntax")
        return self.fail(f"{kind} is not allowed (at {self.segment(node)})")

    def convert(self, node: ast.AST, depth: int = 1) -> sympy.Expr:
        if depth > MAX_DEPTH:
            raise self.fail(_TOO_DEEP)
        if isinstance(node, ast.Constant):
            return self.number(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.UnaryOp):
            if type(node.op) not in _UNARY:
                raise self.bad_operator(node.op, node)
            operand = self.convert(node.operand, depth + 1)
            return self.checked(node, _UNARY[type(node.op)], operand)
        if isinstance(node, ast.BinOp):
            if type(node.op) not in _BINARY:
                raise self.bad_operator(node.op, node)
            left = self.convert(node.left, depth + 1)
            right = self.convert(node.right, depth + 1)
            # Checked before building: Float/0 raises inside mpmath, t/0 gives zoo*t.
            if isinstance(node.op, ast.Div) and not right.free_symbols and float(right) == 0:
                raise self.fail(f"division by zero (at {self.segment(node)})")
            return self.checked(node, _BINARY[type(node.op)], left, right)
        if isinstance(node, ast.Call):
            return self.call(node, depth)
        raise self.reject(node)

    def bad_operator(self, op: ast.AST, node: ast.AST) -> ExpressionError:
        symbol = _OPERATOR_SYMBOLS.get(type(op), type(op).__name__)
        hint = " (use ** for powers)" if symbol == "^" else ""
        return self.fail(f"operator {symbol!r} is not allowed{hint} (at {self.segment(node)})")

    def number(self, node: ast.Constant) -> sympy.Expr:
        value = node.value
        if type(value) not in (int, float):  # bool is an int subclass: excluded
            kind = {str: "a string", bytes: "a bytes literal", bool: "a boolean",
                    complex: "a complex number"}.get(type(value), f"{value!r}")
            raise self.fail(f"{kind} is not allowed (at {self.segment(node)})")
        try:
            number = float(value)
        except OverflowError:
            number = float("inf")
        if not np.isfinite(number):
            raise self.fail(f"the number {self.segment(node)} is out of floating-point range")
        return sympy.Float(number)

    def name(self, node: ast.Name) -> sympy.Expr:
        if node.id in _NAMES:
            return _NAMES[node.id]
        if node.id in _FUNCTIONS:
            raise self.fail(f"{node.id!r} is a function; call it, e.g. {node.id}(t)")
        raise self.fail(f"unknown name {node.id!r}")

    def call(self, node: ast.Call, depth: int) -> sympy.Expr:
        func = node.func
        if not isinstance(func, ast.Name):
            if type(func) in _NODE_NAMES:
                raise self.reject(func)
            raise self.fail(f"only the listed functions can be called (at {self.segment(node)})")
        if func.id not in _FUNCTIONS:
            kind = "is not a function" if func.id in _NAMES else "is not a known function"
            raise self.fail(f"{func.id!r} {kind} (at {self.segment(node)})")
        if node.keywords:
            raise self.fail(f"keyword arguments are not allowed (at {self.segment(node)})")
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                raise self.reject(arg)
        arity, build = _FUNCTIONS[func.id]
        if len(node.args) != arity:
            plural = "" if arity == 1 else "s"
            raise self.fail(
                f"{func.id}() takes {arity} argument{plural} but {len(node.args)} "
                f"{'was' if len(node.args) == 1 else 'were'} given (at {self.segment(node)})"
            )
        args = [self.convert(arg, depth + 1) for arg in node.args]
        return self.checked(node, build, *args)

    def checked(self, node: ast.AST, build, *args: sympy.Expr) -> sympy.Expr:
        """Build one node; a constant result must be a finite real number."""
        result = build(*args)
        if result.free_symbols:
            return result
        value = complex(result.evalf())  # zoo and nan become nan, huge values inf
        if not cmath.isfinite(value):
            raise self.fail(f"{self.segment(node)} is not finite")
        if value.imag != 0:
            raise self.fail(f"{self.segment(node)} is not a real number")
        return result


@functools.lru_cache(maxsize=512)
def _to_sympy(text: str, field: str) -> sympy.Expr:
    """Validate ``text`` and convert it to a SymPy expression in ``t``; memoized (trees are
    immutable), since a scenario's copies and unpickled twins parse the same texts again."""
    if len(text) > MAX_LENGTH:
        reason = f"the text is too long ({len(text)} characters; at most {MAX_LENGTH})"
        raise _error(field, text, reason)
    source = text.strip()  # ast.parse rejects leading whitespace as an indent
    if not source:
        raise _error(field, text, "the expression is empty")
    if _paren_depth(source) > MAX_DEPTH:
        raise _error(field, text, _TOO_DEEP)
    try:
        tree = ast.parse(source, mode="eval")
    except SyntaxError as exc:
        where = f" at column {exc.offset}" if exc.offset else ""
        raise _error(field, text, f"invalid syntax: {exc.msg}{where}") from None
    except ValueError as exc:  # null bytes, on Python versions that raise ValueError
        raise _error(field, text, f"invalid text: {exc}") from None
    return _Converter(source, text, field).convert(tree.body)


# Texts of derivatives are printed so that parse() accepts them again.
class _TextPrinter(StrPrinter):
    def _print_Exp1(self, expr):
        return "e"


_PRINTER = _TextPrinter({"full_prec": False})


def _restore(source: str, field: str, order: int) -> Expression:
    """Unpickle: re-parse the source text and re-differentiate."""
    return Expression.parse(source, field).derivative(order)


@functools.lru_cache(maxsize=512)
def _lambdify(expr: sympy.Expr):
    """The NumPy function of a validated tree in ``t``; memoized, since every simulation of a
    scenario re-builds its references and disturbances and code generation is most of that."""
    return sympy.lambdify((_T,), expr, modules="numpy")


@functools.lru_cache(maxsize=512)
def _differentiated(expr: sympy.Expr, n: int) -> tuple[str, sympy.Expr]:
    """The ``n``-th derivative in ``t`` and its text; memoized as :func:`_lambdify`."""
    d = sympy.diff(expr, _T, n)
    return _PRINTER.doprint(d), d


class Expression:
    """A validated expression in the time ``t``, evaluated with NumPy.

    Create instances with :meth:`parse`; the constructor takes an already
    validated SymPy tree and is not part of the public API.

    Attributes
    ----------
    text : str
        The original text (for a derivative: its SymPy form, which
        :meth:`parse` accepts again).
    field : str
        Dotted name of the scenario field, used in error messages; a
        derivative appends one ``'`` per order.
    is_constant : bool
        True when the expression does not depend on ``t``.

    Notes
    -----
    Equality and hashing use :attr:`text` only. Pickling stores the source
    text, the field and the derivative order, and re-parses on loading.

    Examples
    --------
    >>> import numpy as np
    >>> z = Expression.parse("0.5*sin(0.5*t)", field="reference.z")
    >>> z(np.array([0.0, np.pi]))
    array([0. , 0.5])
    >>> z.derivative().text
    '0.25*cos(0.5*t)'
    """

    __slots__ = (
        "_text", "_field", "_expr", "_value", "_func", "_source", "_source_field", "_order"
    )

    def __init__(self, text: str, field: str, expr: sympy.Expr,
                 source: str, source_field: str, order: int) -> None:
        self._text = text
        self._field = field
        self._expr = expr
        self._source = source
        self._source_field = source_field
        self._order = order
        if expr.free_symbols:
            self._value = None
            self._func = _lambdify(expr)
        else:
            self._value = float(expr)
            self._func = None

    @classmethod
    def parse(cls, text: str | int | float, field: str = "expression") -> Expression:
        """Validate and compile a scenario expression.

        Parameters
        ----------
        text : str or int or float
            Expression in ``t`` (see the module docstring for the grammar),
            or a number, which becomes a constant expression.
        field : str, optional
            Dotted name of the scenario field, used in error messages.

        Returns
        -------
        Expression

        Raises
        ------
        ExpressionError
            If the text is not a string or number, is longer than 1000
            characters, nests deeper than 50 levels, uses anything outside
            the whitelist, or contains a constant part that is not a finite
            real number (``1/0``, ``log(0)``, ``sqrt(-1)``, ``10**1000``).

        Examples
        --------
        >>> Expression.parse(2).is_constant
        True
        >>> Expression.parse("os.system('ls')", field="reference.z")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        quadsmc.scenario.expressions.ExpressionError: reference.z = "os.system('ls')": attribute access ...
        """
        if isinstance(text, (bool, np.bool_)) or not isinstance(
            text, (str, int, float, np.integer, np.floating)
        ):
            reason = f"expected a string or a number, got {type(text).__name__}"
            raise _error(field, repr(text), reason)
        if not isinstance(text, str):
            try:
                number = float(text)
            except OverflowError:  # an int beyond the float range
                number = float("inf")
            if not np.isfinite(number):
                raise _error(field, repr(text), "the number is not finite")
            is_float = isinstance(text, (float, np.floating))
            text = repr(number) if is_float else str(int(text))
        expr = _to_sympy(text, field)
        return cls(text, field, expr, text, field, 0)

    @property
    def text(self) -> str:
        return self._text

    @property
    def field(self) -> str:
        return self._field

    @property
    def is_constant(self) -> bool:
        return self._value is not None

    def __call__(self, t) -> np.ndarray:
        """Evaluate at the times ``t``.

        Parameters
        ----------
        t : float or array_like
            Times, s.

        Returns
        -------
        numpy.ndarray
            Float array with the shape of ``np.asarray(t)`` (0-d for a
            scalar). NumPy's usual warnings apply where the value is
            inf or nan (e.g. ``log(t)`` at ``t = 0``).
        """
        times = np.asarray(t, dtype=float)
        if self._func is None:
            return np.full(times.shape, self._value)
        out = self._func(times)
        if out is times:  # the expression "t": never hand back the caller's array
            return times.copy()
        return np.asarray(out, dtype=float)

    def derivative(self, n: int = 1) -> Expression:
        """Return the ``n``-th time derivative, computed symbolically.

        Parameters
        ----------
        n : int, optional
            Order, ``n >= 0``; ``n = 0`` returns ``self``.

        Returns
        -------
        Expression
            Unit: the unit of this expression per s**n. The derivatives of
            ``step`` and ``sign`` are 0; ``abs``, ``min``, ``max`` and
            ``sat`` use their one-sided slopes.

        Examples
        --------
        >>> Expression.parse("sin(0.8*t)").derivative(2).text
        '-0.64*sin(0.8*t)'
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
            raise TypeError(f"n must be an int, got {type(n).__name__}")
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        if n == 0:
            return self
        text, expr = _differentiated(self._expr, int(n))
        return type(self)(text, self._field + "'" * int(n), expr,
                          self._source, self._source_field, self._order + int(n))

    def __reduce__(self):
        return (_restore, (self._source, self._source_field, self._order))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Expression):
            return NotImplemented
        return self._text == other._text

    def __hash__(self) -> int:
        return hash(self._text)

    def __repr__(self) -> str:
        return f"Expression({self._text!r}, field={self._field!r})"


def parse_channels(
    mapping: Mapping[str, str | float], allowed: tuple[str, ...], section: str
) -> dict[str, Expression]:
    """Parse a scenario section of named expression channels.

    Parameters
    ----------
    mapping : Mapping[str, str or float]
        Channel name -> expression text or number, e.g.
        ``{"z": "0.5*sin(0.5*t)", "psi": 0}``.
    allowed : tuple of str
        Channel names accepted in this section.
    section : str
        Section name, used for the fields ``f"{section}.{name}"``.

    Returns
    -------
    dict[str, Expression]
        Parsed channels, in the order of ``mapping``.

    Raises
    ------
    ExpressionError
        For an unknown channel name or an invalid expression.

    Examples
    --------
    >>> refs = parse_channels({"z": "2"}, ("x", "y", "z", "psi"), "reference")
    >>> refs["z"].field
    'reference.z'
    """
    if not isinstance(mapping, Mapping):
        raise ExpressionError(
            f"{section}: expected a table of channels ({', '.join(allowed)}), "
            f"got {type(mapping).__name__}", section, repr(mapping))
    channels = {}
    for name, value in mapping.items():
        field = f"{section}.{name}"
        if name not in allowed:
            raise ExpressionError(
                f"{field}: unknown channel {name!r}; expected one of {', '.join(allowed)}",
                field, repr(value))
        channels[name] = Expression.parse(value, field)
    return channels
