"""Tests for quadsmc.scenario.expressions: values, symbolic derivatives, safety."""

import ast
import builtins
import functools
import inspect
import pickle
import time

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import quadsmc.scenario.expressions as expressions
from quadsmc.scenario.expressions import Expression, ExpressionError, parse_channels

TIMES = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)
TIME_ARRAYS = st.lists(TIMES, min_size=1, max_size=8).map(np.array)

# text -> (f, f', f'') in closed form
CLOSED_FORMS = {
    "sin(0.8*t)": (
        lambda t: np.sin(0.8 * t),
        lambda t: 0.8 * np.cos(0.8 * t),
        lambda t: -0.64 * np.sin(0.8 * t),
    ),
    "5*sin(4*t)*cos(3*t)": (
        lambda t: 5 * np.sin(4 * t) * np.cos(3 * t),
        lambda t: 20 * np.cos(4 * t) * np.cos(3 * t) - 15 * np.sin(4 * t) * np.sin(3 * t),
        lambda t: -125 * np.sin(4 * t) * np.cos(3 * t) - 120 * np.cos(4 * t) * np.sin(3 * t),
    ),
    "3*(cos(0.5*t) + sin(2*t))": (
        lambda t: 3 * (np.cos(0.5 * t) + np.sin(2 * t)),
        lambda t: 3 * (-0.5 * np.sin(0.5 * t) + 2 * np.cos(2 * t)),
        lambda t: 3 * (-0.25 * np.cos(0.5 * t) - 4 * np.sin(2 * t)),
    ),
    "0.5*sin(0.5*t)": (
        lambda t: 0.5 * np.sin(0.5 * t),
        lambda t: 0.25 * np.cos(0.5 * t),
        lambda t: -0.125 * np.sin(0.5 * t),
    ),
    "t**3 - 2*t": (lambda t: t**3 - 2 * t, lambda t: 3 * t**2 - 2, lambda t: 6 * t),
    "exp(-0.5*t)*cos(t)": (
        lambda t: np.exp(-0.5 * t) * np.cos(t),
        lambda t: np.exp(-0.5 * t) * (-0.5 * np.cos(t) - np.sin(t)),
        lambda t: np.exp(-0.5 * t) * (-0.75 * np.cos(t) + np.sin(t)),
    ),
    "atan(t)": (np.arctan, lambda t: 1 / (1 + t**2), lambda t: -2 * t / (1 + t**2) ** 2),
    "sqrt(1 + t**2)": (
        lambda t: np.sqrt(1 + t**2),
        lambda t: t / np.sqrt(1 + t**2),
        lambda t: (1 + t**2) ** -1.5,
    ),
    "2**t / e": (
        lambda t: 2**t / np.e,
        lambda t: np.log(2) * 2**t / np.e,
        lambda t: np.log(2) ** 2 * 2**t / np.e,
    ),
    "tanh(t) + cosh(0.1*t)": (
        lambda t: np.tanh(t) + np.cosh(0.1 * t),
        lambda t: 1 / np.cosh(t) ** 2 + 0.1 * np.sinh(0.1 * t),
        lambda t: -2 * np.tanh(t) / np.cosh(t) ** 2 + 0.01 * np.cosh(0.1 * t),
    ),
    "atan2(sin(t), 2)": (
        lambda t: np.arctan2(np.sin(t), 2),
        lambda t: 2 * np.cos(t) / (4 + np.sin(t) ** 2),
        lambda t: (-2 * np.sin(t) * (4 + np.sin(t) ** 2) - 4 * np.sin(t) * np.cos(t) ** 2)
        / (4 + np.sin(t) ** 2) ** 2,
    ),
    "-pi*t + +2": (lambda t: -np.pi * t + 2, lambda t: -np.pi + 0 * t, lambda t: 0 * t),
}

PAPER_EXPRESSIONS = ["5*sin(4*t)*cos(3*t)", "0.5*sin(0.5*t)", "2", "3*(cos(0.5*t) + sin(2*t))"]

# hostile or malformed text -> substring expected in the reason
HOSTILE = {
    "__import__('os').system('ls')": "attribute access",
    "os.system": "attribute access",
    "t.__class__": "attribute access",
    "[1,2]": "list",
    '"a"': "string",
    "lambda: 1": "lambda",
    "t if t else 1": "conditional",
    "t > 1": "comparison",
    "t and 1": "boolean",
    "not t": "'not'",
    "sin(t, 2)": "takes 1 argument",
    "sin()": "takes 1 argument",
    "atan2(t)": "takes 2 arguments",
    "sin(x=t)": "keyword",
    "sin(*t)": "starred",
    "foo(t)": "'foo'",
    "x": "unknown name 'x'",
    "__import__": "unknown name",
    "sin": "is a function",
    "pi(2)": "not a function",
    "t[0]": "subscripting",
    "f'{t}'": "f-string",
    "[t for t in (1,)]": "comprehension",
    "(t := 1)": "assignment",
    "t ^ 2": "use **",
    "t // 2": "'//'",
    "1j": "complex",
    "True": "boolean",
    "sin(t": "invalid syntax",
    "": "empty",
    "   ": "empty",
    "1/0": "division by zero",
    "t/(pi - pi)": "division by zero",
    "log(0)": "not finite",
    "sqrt(-1)": "not a real number",
    "asin(2)": "not a real number",
    "1e400": "out of floating-point range",
    "9**9**9": "not finite",
    "(10**10)**(10**10)": "not finite",
    "10**1000": "not finite",
    "10**10**10**10": "not finite",
    "t*exp(1e300)": "not finite",
    "(" * 60 + "t" + ")" * 60: "nested too deeply",
    "(" * 300 + "t" + ")" * 300: "nested too deeply",
    "sin(" * 60 + "t" + ")" * 60: "nested too deeply",
    "-" * 900 + "t": "nested too deeply",
    "t+" * 2500 + "t": "too long",
}


def _close(actual, expected):
    np.testing.assert_allclose(actual, expected, rtol=1e-10, atol=1e-10)


@functools.cache
def _derivatives(text):
    """(f, f', f'') of ``text``, parsed once per test run."""
    expr = Expression.parse(text)
    return expr, expr.derivative(), expr.derivative(2)


@pytest.mark.parametrize("text", list(CLOSED_FORMS))
@settings(max_examples=25, deadline=None)
@given(t=TIME_ARRAYS)
def test_values_and_derivatives_match_closed_forms(text, t):
    for expr, reference in zip(_derivatives(text), CLOSED_FORMS[text]):
        _close(expr(t), reference(t))


@settings(max_examples=50, deadline=None)
@given(t=TIMES)
def test_chained_derivatives_equal_direct_derivative(t):
    _, d1, d2 = _derivatives("5*sin(4*t)*cos(3*t)")
    _close(d1.derivative()(t), d2(t))


def test_derivative_fields_count_primes():
    expr = Expression.parse("t**3", field="reference.z")
    assert expr.derivative().derivative().field == expr.derivative(2).field == "reference.z''"
    assert expr.derivative(0) is expr


# text -> (f, f') for the non-smooth functions, away from their kinks
PIECEWISE = {
    "abs(t - 1)": (lambda t: np.abs(t - 1), lambda t: np.sign(t - 1), 1.0),
    "sign(t)": (np.sign, lambda t: 0 * t, 0.0),
    "step(t - 2)": (lambda t: np.heaviside(t - 2, 1.0), lambda t: 0 * t, 2.0),
    "min(t, 1)": (lambda t: np.minimum(t, 1), lambda t: (t < 1) * 1.0, 1.0),
    "max(2*t, 1)": (lambda t: np.maximum(2 * t, 1), lambda t: 2.0 * (2 * t > 1), 0.5),
    "sat(t)": (lambda t: np.clip(t, -1, 1), lambda t: 1.0 * (np.abs(t) < 1), 1.0),
}


@pytest.mark.parametrize("text", list(PIECEWISE))
@settings(max_examples=25, deadline=None)
@given(t=TIMES)
def test_piecewise_values_and_slopes(text, t):
    f, slope, kink = PIECEWISE[text]
    assume(min(abs(t - kink), abs(t + kink)) > 1e-6)
    expr, d1, d2 = _derivatives(text)
    _close(expr(t), f(t))
    _close(d1(t), slope(t))
    _close(d2(t), 0.0)


def test_step_is_one_at_zero_and_has_zero_derivative():
    step = Expression.parse("step(t)")
    assert step(0.0) == 1.0 and step(-1e-12) == 0.0
    assert step.derivative().is_constant and step.derivative()(0.0) == 0.0


@pytest.mark.parametrize("value", ["2", 2, 2.0, "pi/2", "-3*e", "sin(1)", np.float32(0.5), -7])
def test_constants_have_exactly_zero_derivative_with_the_input_shape(value):
    expr = Expression.parse(value)
    assert expr.is_constant
    d1, d2 = expr.derivative(), expr.derivative(2)
    assert d1.is_constant and d2.is_constant
    t = np.linspace(0.0, 1.0, 12).reshape(3, 4)
    assert np.all(expr(t) == expr(t)[0, 0])
    for d in (d1, d2):
        out = d(t)
        assert out.shape == (3, 4) and out.dtype == np.float64
        assert np.all(out == 0.0)


def test_numbers_become_constant_expressions_with_their_text():
    assert Expression.parse(2).text == "2"
    assert Expression.parse(0.5).text == "0.5"
    assert Expression.parse(2) == Expression.parse("2")
    assert Expression.parse(-3)(1.0) == -3.0


@pytest.mark.parametrize("text", PAPER_EXPRESSIONS)
def test_paper_expressions_parse_and_keep_their_text(text):
    expr = Expression.parse(text, field="reference.z")
    assert expr.text == text and expr.field == "reference.z"
    assert np.all(np.isfinite(expr(np.linspace(0.0, 30.0, 301))))
    assert np.all(np.isfinite(expr.derivative(2)(np.linspace(0.0, 30.0, 301))))


@pytest.mark.parametrize("text", ["t", "2", "5*sin(4*t)*cos(3*t)", "min(t, 1)"])
@pytest.mark.parametrize(
    "times", [0.5, 3, np.float64(2.0), [1.0, 2.0], np.arange(12).reshape(3, 4), np.empty(0)]
)
def test_output_is_a_float_array_with_the_input_shape(text, times):
    out = Expression.parse(text)(times)
    assert isinstance(out, np.ndarray)
    assert out.dtype == np.float64
    assert out.shape == np.asarray(times).shape


def test_identity_does_not_return_the_callers_array():
    times = np.array([1.0, 2.0])
    out = Expression.parse("t")(times)
    out[0] = 99.0
    assert times[0] == 1.0


@pytest.mark.parametrize("text", list(HOSTILE))
def test_hostile_or_malformed_text_is_rejected_with_a_clear_message(text):
    start = time.perf_counter()
    with pytest.raises(ExpressionError) as info:
        Expression.parse(text, field="reference.z")
    assert time.perf_counter() - start < 1.0
    message = str(info.value)
    assert message.startswith("reference.z = ")
    assert repr(text[:60])[1:-1] in message
    assert HOSTILE[text] in message
    assert "expected an expression in t" in message
    assert info.value.field == "reference.z" and info.value.text == text
    assert isinstance(info.value, ValueError)


def test_rejection_message_names_the_offending_part():
    with pytest.raises(ExpressionError) as info:
        Expression.parse("os.system('ls')", field="reference.z")
    assert str(info.value).startswith(
        "reference.z = \"os.system('ls')\": attribute access is not allowed (at 'os.system'); "
        "expected an expression in t using + - * / ** and sin, cos,"
    )


@pytest.mark.parametrize(
    "value", [None, True, [1.0], {"t": 1}, float("inf"), float("nan"), 10**400]
)
def test_values_that_are_not_finite_numbers_or_strings_are_rejected(value):
    with pytest.raises(ExpressionError, match=r"^disturbance\.f = "):
        Expression.parse(value, field="disturbance.f")


def test_long_text_is_rejected_before_parsing(monkeypatch):
    def no_parse(*args, **kwargs):
        raise AssertionError("ast.parse was called")

    monkeypatch.setattr(expressions.ast, "parse", no_parse)
    with pytest.raises(ExpressionError, match="too long"):
        Expression.parse("t" * 5000)


def test_depth_limit_allows_ordinary_nesting():
    nested = "sin(" * 20 + "t" + ")" * 20
    assert Expression.parse(nested)(0.0) == 0.0


def test_user_text_never_reaches_eval_or_exec(monkeypatch):
    # What this proves: while parsing, evaluating and differentiating, the
    # only code that is ever executed is lambdify's generated function (and
    # its "from numpy import ..." lines); eval is never called, and
    # compile only sees the user text with PyCF_ONLY_AST, i.e. ast.parse.
    # It does not prove lambdify's printer is correct, only that the
    # printed code came from the validated SymPy tree.
    calls = []

    def spy(name, real):
        def wrapper(source, *args, **kwargs):
            calls.append((name, source, args, kwargs))
            return real(source, *args, **kwargs)

        return wrapper

    for name in ("eval", "exec", "compile"):
        monkeypatch.setattr(builtins, name, spy(name, getattr(builtins, name)))

    text = "5*sin(4*t)*cos(3*t) + abs(t) + step(t)"
    expr = Expression.parse(text)
    expr(np.linspace(0.0, 1.0, 5))
    expr.derivative(2)(0.5)
    with pytest.raises(ExpressionError):
        Expression.parse("__import__('os').system('echo hacked')")
    monkeypatch.undo()

    assert not [c for c in calls if c[0] == "eval"]
    for name, source, args, kwargs in calls:
        if name == "compile":
            flags = args[2] if len(args) > 2 else kwargs.get("flags", 0)
            if flags & ast.PyCF_ONLY_AST:
                continue  # ast.parse: builds a tree, runs nothing
            assert source.startswith("def _lambdifygenerated(")
        elif isinstance(source, str):
            assert source.startswith(("from ", "import "))
        else:
            assert source.co_filename.startswith("<lambdifygenerated-")
    assert any(name == "exec" for name, *_ in calls)  # the spy did see lambdify


def test_module_never_names_eval_exec_or_sympify():
    tree = ast.parse(inspect.getsource(expressions))
    names = {node.id for node in ast.walk(tree) if isinstance(node, ast.Name)}
    names |= {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)}
    assert not names & {"eval", "exec", "compile", "sympify", "parse_expr", "__import__"}


@pytest.mark.parametrize("text", ["5*sin(4*t)*cos(3*t)", "max(t, 1)*abs(t)", "e**t/3", "sqrt(t)"])
def test_derivative_texts_parse_again(text):
    t = np.linspace(0.1, 3.0, 7)
    for order in (1, 2):
        d = Expression.parse(text).derivative(order)
        _close(Expression.parse(d.text)(t), d(t))


def test_pickle_round_trip_reparses():
    expr = Expression.parse("5*sin(4*t)*cos(3*t)", field="reference.z")
    t = np.linspace(0.0, 2.0, 9)
    for original in (expr, expr.derivative(), expr.derivative(2), Expression.parse(2)):
        copy = pickle.loads(pickle.dumps(original))
        assert copy == original and copy.field == original.field
        assert np.array_equal(copy(t), original(t))
    assert b"sympy" not in pickle.dumps(expr)  # text, not the SymPy tree


def test_expression_error_pickles():
    with pytest.raises(ExpressionError) as info:
        Expression.parse("x", field="reference.z")
    copy = pickle.loads(pickle.dumps(info.value))
    assert str(copy) == str(info.value) and copy.field == "reference.z" and copy.text == "x"


def test_equality_and_hash_use_the_text():
    a, b = Expression.parse("t", field="a"), Expression.parse("t", field="b")
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != Expression.parse("2*t") and a != "t"
    assert repr(a) == "Expression('t', field='a')"


@pytest.mark.parametrize("n, error", [(-1, ValueError), (1.0, TypeError), (True, TypeError)])
def test_derivative_order_is_validated(n, error):
    with pytest.raises(error):
        Expression.parse("t").derivative(n)


def test_evaluation_is_fast():
    times = np.linspace(0.0, 60.0, 20_000)
    for text in PAPER_EXPRESSIONS:
        expr = Expression.parse(text)
        best = min(_duration(expr, times) for _ in range(30))
        assert best < 1e-3, (text, best)


def _duration(expr, times):
    start = time.perf_counter()
    expr(times)
    return time.perf_counter() - start


def test_parse_channels():
    mapping = {"z": "0.5*sin(0.5*t)", "psi": 0}
    channels = parse_channels(mapping, ("x", "y", "z", "psi"), "reference")
    assert list(channels) == ["z", "psi"]
    assert channels["z"].field == "reference.z" and channels["psi"].is_constant


def test_parse_channels_rejects_unknown_channels():
    with pytest.raises(ExpressionError) as info:
        parse_channels({"w": "t"}, ("x", "y", "z", "psi"), "reference")
    assert "reference.w" in str(info.value) and "x, y, z, psi" in str(info.value)


def test_parse_channels_names_the_field_of_a_bad_value():
    with pytest.raises(ExpressionError, match=r"^reference\.z = 'os\.system'"):
        parse_channels({"x": "t", "z": "os.system"}, ("x", "z"), "reference")


def test_parse_channels_requires_a_mapping():
    with pytest.raises(ExpressionError, match="^reference: expected a table"):
        parse_channels(["t"], ("x",), "reference")
