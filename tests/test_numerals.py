"""Number text: ASCII decimal notation only (workbench.core.numerals)."""

import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from workbench.core.numerals import parse_integer, parse_real


@pytest.mark.parametrize("text, value", [
    ("0.01", 0.01), ("1e-3", 1e-3), ("-2.5E+2", -250.0), (".5", 0.5), ("5.", 5.0),
    ("+7", 7.0), (" 3 ", 3.0), ("0", 0.0), ("0e-999", 0.0), ("2.3e-308", 2.3e-308)])
def test_decimal_notation_is_read_as_float_reads_it(text, value):
    assert parse_real(text, "tau") == value


@pytest.mark.parametrize("text", [
    "１２", "1_0", "nan", "inf", "-Infinity", "0x10", "1e", "", " ", "1 0", "١", "1,5",
    "1e400", "1e-320", "1e-400", "4.9e-324", "\u20071", "1\n"])
def test_everything_else_is_refused_naming_the_parameter(text):
    with pytest.raises(ValueError, match=r"^tau must be"):
        parse_real(text, "tau")


@pytest.mark.parametrize("text", ["１２", "1_0", "1.0", "1e3", "", "+", "٣", "9" * 401])
def test_integers_are_ascii_digits(text):
    with pytest.raises(ValueError, match=r"^seed must be an integer"):
        parse_integer(text, "seed")


def test_subnormals_are_refused_and_the_smallest_normal_is_not():
    assert parse_real(repr(sys.float_info.min), "x") == sys.float_info.min
    with pytest.raises(ValueError, match="smallest normal"):
        parse_real(repr(sys.float_info.min / 2), "x")


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_every_normal_double_round_trips(value):
    if value != 0 and abs(value) < sys.float_info.min:
        return
    assert parse_real(repr(value), "x") == value


@given(st.text(max_size=30))
def test_any_text_is_a_float_or_a_value_error(text):
    try:
        value = parse_real(text, "x")
    except ValueError as exc:
        assert str(exc).startswith("x must be")
    else:
        assert value == float(text.strip(" \t"))
