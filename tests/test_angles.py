"""Safe parsing of numbers and pi expressions (sipctl.angles): the values the CLI accepts."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sipctl.angles import parse_number, parse_pair
from sipctl.errors import ParameterError


@pytest.mark.parametrize("text, value", [
    ("pi/4", math.pi / 4), ("-pi/4", -math.pi / 4), ("-6*pi", -6 * math.pi), ("2*pi", 2 * math.pi),
    ("1.5e-3", 1.5e-3), ("3", 3.0), (" -(pi + 1)/2 ", -(math.pi + 1) / 2), ("+pi", math.pi),
    ("pi*pi/pi", math.pi), ("-.5", -0.5),
])
def test_parse_number_evaluates_the_whitelisted_grammar(text, value):
    assert parse_number(text) == pytest.approx(value, rel=1e-15)


@pytest.mark.parametrize("text", [
    "__import__('os').system('true')", "2**3", "abs(-1)", "e", "x", "nan", "inf", "-inf", "1e999",
    "1/0", "", "  ", "pi pi", "True", "1j", "[1]", "'1'", "pi.real", "lambda: 1", "1 if 1 else 2",
    "9" * 400, "1" + "*1" * 150,
])
def test_parse_number_rejects_everything_else(text):
    with pytest.raises(ParameterError):
        parse_number(text)


@pytest.mark.parametrize("value", [True, None, float("nan"), float("inf"), [1.0]])
def test_parse_number_rejects_non_numbers_and_non_finite_values(value):
    with pytest.raises(ParameterError):
        parse_number(value)


def test_error_names_the_parameter():
    with pytest.raises(ParameterError, match="^m: "):
        parse_number("abc", "m")


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_any_finite_float_round_trips_through_its_repr(x):
    assert parse_number(repr(x)) == x


@given(st.integers(-50, 50), st.integers(1, 50))
def test_multiples_of_pi_parse_like_floats(a, b):
    assert parse_number(f"{a}*pi/{b}") == pytest.approx(a * math.pi / b, rel=1e-14, abs=1e-300)


def test_parse_pair_accepts_text_and_lists():
    assert parse_pair("pi/4 -pi/4") == pytest.approx((math.pi / 4, -math.pi / 4))
    assert parse_pair("pi/4,-pi/4") == pytest.approx((math.pi / 4, -math.pi / 4))
    assert parse_pair(["2*pi", -1]) == pytest.approx((2 * math.pi, -1.0))
    for bad in ("pi", "1 2 3", [1], "a b"):
        with pytest.raises(ParameterError):
            parse_pair(bad)
