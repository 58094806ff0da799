"""Declared block parameters (controllers._params): the metadata the FMU adapter reads, the
range and type checks with their messages, the angle wrap and the row parser.

The parameter classes are defined inside the tests so that `param` runs while a test runs
(mutation testing only sees code that a test executes)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import pytest

from controllers._params import param, parse_rows, validate, wrap_angle


def make_params():
    @dataclass(frozen=True)
    class DemoParams:
        gain: float = param(2.0, "1/s", "a gain", lo=0.0, lo_open=True, tunable=True)
        share: float = param(0.5, "1", "a share", lo=0.0, hi=1.0)
        free: float = param(-3.0, "m", "no bounds")
        count: int = param(3, "1", "a count", lo=0)
        name: str = param("a", "", "a text")
        flag: bool = param(False, "", "a switch")

    return DemoParams


def test_param_metadata_and_default():
    demo = make_params()
    meta = {f.name: dict(f.metadata) for f in fields(demo)}
    assert meta["gain"] == {"unit": "1/s", "description": "a gain", "lo": 0.0, "hi": None,
                            "lo_open": True, "tunable": True}
    # lo_open and tunable default to False; lo and hi to None
    assert meta["share"] == {"unit": "1", "description": "a share", "lo": 0.0, "hi": 1.0,
                             "lo_open": False, "tunable": False}
    assert meta["free"] == {"unit": "m", "description": "no bounds", "lo": None, "hi": None,
                            "lo_open": False, "tunable": False}
    p = demo()
    assert (p.gain, p.share, p.free, p.count, p.name, p.flag) == (2.0, 0.5, -3.0, 3, "a", False)
    validate(p)


def test_validate_turns_an_int_into_a_float_in_place():
    p = make_params()(gain=6, free=-1)
    validate(p)
    assert (p.gain, p.free) == (6.0, -1.0)
    assert type(p.gain) is float and type(p.free) is float
    # an int field stays an int
    q = make_params()(count=7)
    validate(q)
    assert q.count == 7 and type(q.count) is int


@pytest.mark.parametrize(("kw", "message"), [
    ({"gain": "6"}, "DemoParams.gain = '6': expected float"),
    ({"gain": True}, "DemoParams.gain = True: expected float"),
    ({"count": True}, "DemoParams.count = True: expected int"),
    ({"count": 2.0}, "DemoParams.count = 2.0: expected int"),
    ({"name": 1}, "DemoParams.name = 1: expected str"),
    ({"flag": 1}, "DemoParams.flag = 1: expected bool"),
    ({"free": math.inf}, "DemoParams.free = inf: must be finite"),
    ({"free": math.nan}, "DemoParams.free = nan: must be finite"),
    ({"gain": 0.0}, "DemoParams.gain = 0.0: must be > 0.0"),
    ({"gain": -1}, "DemoParams.gain = -1.0: must be > 0.0"),
    ({"share": -0.1}, "DemoParams.share = -0.1: must be >= 0.0"),
    ({"share": 1.5}, "DemoParams.share = 1.5: must be <= 1.0"),
    ({"count": -1}, "DemoParams.count = -1: must be >= 0"),
])
def test_validate_refuses_with_the_field_and_value(kw, message):
    with pytest.raises(ValueError) as err:
        validate(make_params()(**kw))
    assert str(err.value) == message


def test_validate_bounds_are_as_declared():
    demo = make_params()
    for kw in ({"share": 0.0}, {"share": 1.0}, {"count": 0}, {"gain": 1e-300},
               {"flag": True}, {"name": ""}):
        validate(demo(**kw))  # closed bounds include their end; a bool field takes a bool


@pytest.mark.parametrize(("a", "wrapped"), [
    (0.0, 0.0), (1.0, 1.0), (2.5, 2.5), (-2.5, -2.5),
    (math.pi, -math.pi), (-math.pi, -math.pi),   # [-pi, pi): +pi maps to -pi
    (1.0 + 2.0 * math.pi, 1.0), (-1.0 - 4.0 * math.pi, -1.0), (3.5, 3.5 - 2.0 * math.pi),
])
def test_wrap_angle(a, wrapped):
    assert wrap_angle(a) == pytest.approx(wrapped, rel=0.0, abs=4e-15)
    assert -math.pi <= wrap_angle(a) < math.pi


def test_parse_rows():
    assert parse_rows("1 2; 3.5 -4", 2, "W") == [(1.0, 2.0), (3.5, -4.0)]
    # commas or blanks between numbers; empty chunks (a trailing ';', ';;') are skipped
    assert parse_rows(" 1,2 ;; 3, 4 ;", 2, "W") == [(1.0, 2.0), (3.0, 4.0)]
    assert parse_rows("; 5 6", 2, "W") == [(5.0, 6.0)]
    assert parse_rows("", 3, "W") == [] and parse_rows("  ", 3, "W") == []


@pytest.mark.parametrize(("text", "message"), [
    ("1 2 3", "W.f: '1 2 3' needs 2 numbers"),
    ("1 2; 3", "W.f: '3' needs 2 numbers"),
    ("1 x", "W.f: '1 x' is not numeric"),
    ("1 inf", "W.f: '1 inf' is not finite"),
    ("nan 1", "W.f: 'nan 1' is not finite"),
])
def test_parse_rows_refuses_with_the_chunk(text, message):
    with pytest.raises(ValueError) as err:
        parse_rows(text, 2, "W.f")
    assert str(err.value) == message
