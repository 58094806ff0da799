"""The zero-order TSK engine (controllers.fuzzy) on small systems computed by hand: weights
that do not sum to one, no rule firing, and the loader's check on the breakpoints.

The shipped rule tables are partitions of unity (tests/test_rule_tables.py), so there the
weights always sum to one and these cases never arise; a system built by a user can."""

from __future__ import annotations

import pytest

from controllers.fuzzy import PiecewiseLinear, Rule, TskSystem, _load_sets


def ramp_up(a, b):
    return PiecewiseLinear((a, b), (0.0, 1.0))


def ramp_down(a, b):
    return PiecewiseLinear((a, b), (1.0, 0.0))


def system():
    # x: LOW falls 1 -> 0 on [0, 1], HIGH rises 0 -> 1 on [0.5, 1] (they overlap, sum != 1)
    # y: ANY = 1 everywhere.
    sets = {"x": {"LOW": ramp_down(0.0, 1.0), "HIGH": ramp_up(0.5, 1.0)},
            "y": {"ANY": PiecewiseLinear((0.0,), (1.0,))}}
    rules = [Rule((("x", "LOW"), ("y", "ANY")), (10.0, -1.0)),
             Rule((("x", "HIGH"),), (40.0, 3.0))]
    return TskSystem(sets, rules, n_outputs=2)


def test_weighted_average_with_weights_not_summing_to_one():
    # x = 0.75: LOW = 0.25, HIGH = 0.5; total 0.75:
    # out = (0.25 * 10 + 0.5 * 40) / 0.75 = 22.5 / 0.75 = 30, (0.25 * -1 + 0.5 * 3) / 0.75 = 5/3
    out = system().evaluate({"x": 0.75, "y": 0.0})
    assert out == pytest.approx((30.0, 5.0 / 3.0), rel=1e-14)
    # x = 0.25: only LOW (0.75) fires: the output is its consequent whatever the weight.
    assert system().evaluate({"x": 0.25, "y": 7.0}) == pytest.approx((10.0, -1.0), rel=1e-14)


def test_no_rule_firing_gives_zero():
    sets = {"x": {"NEAR": ramp_down(0.0, 1.0)}}
    tsk = TskSystem(sets, [Rule((("x", "NEAR"),), (5.0, 2.0, -1.0))], n_outputs=3)
    assert tsk.evaluate({"x": 2.0}) == (0.0, 0.0, 0.0)
    assert tsk.evaluate({"x": 0.5}) == pytest.approx((5.0, 2.0, -1.0), rel=1e-15)


def test_product_and():
    # Two antecedents: the weight is the product. A rule with A = 0.5, B = 0.5 (w = 0.25)
    # against a rule with C = 0.75 alone: out = (0.25 * 4 + 0.75 * 0) / 1.0 = 1.
    sets = {"x": {"A": ramp_up(0.0, 1.0), "C": ramp_down(0.0, 2.0)},
            "y": {"B": ramp_down(0.0, 2.0)}}
    tsk = TskSystem(sets, [Rule((("x", "A"), ("y", "B")), (4.0,)), Rule((("x", "C"),), (0.0,))],
                    n_outputs=1)
    assert tsk.evaluate({"x": 0.5, "y": 1.0}) == pytest.approx((1.0,), rel=1e-15)


def test_loader_refuses_decreasing_breakpoints():
    table = {"distance": {"N": {"points": [[0.0, 1.0], [0.2, 0.5], [0.1, 0.0]]}}}
    with pytest.raises(ValueError) as err:
        _load_sets(table)
    assert str(err.value) == "fuzzy_rules.toml: set distance.N: x must not decrease"
    ok = _load_sets({"distance": {"N": {"points": [[0.0, 1.0], [0.0, 0.5], [0.1, 0.0]]}}})
    assert ok["distance"]["N"](0.05) == pytest.approx(0.25)
