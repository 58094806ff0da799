"""G_F(s) = 1/(0.2 s + 1), discretised exactly for a held input (controllers.output_filter)."""

from __future__ import annotations

import math

import pytest

from controllers.output_filter import FilterParams, OutputFilter

TAU = 0.2


def run(blk: OutputFilter, u: tuple[float, float], h: float, n: int) -> list[tuple[float, float]]:
    """Outputs at the communication points 0, h, ..., n h with the input held at u."""
    out = [blk.outputs(0.0, u)]
    for k in range(n):
        blk.step(k * h, h, u)
        out.append(blk.outputs((k + 1) * h, u))
    return out


def test_default_time_constant_is_the_papers():
    assert FilterParams().tau == 0.2


@pytest.mark.parametrize("h", [0.001, 0.01, 0.05, 0.2, 0.7])
def test_step_response_at_communication_points(h):
    n = round(2.0 / h)
    ys = run(OutputFilter(), (1.0, -3.0), h, n)
    for k, (yl, yd) in enumerate(ys):
        t = k * h
        assert yl == pytest.approx(1.0 - math.exp(-t / TAU), abs=1e-12)
        assert yd == pytest.approx(-3.0 * (1.0 - math.exp(-t / TAU)), abs=3e-12)


def test_independent_of_step_size():
    # t = 0.4 s in 1, 4, 40 and 400 steps: the same value.
    ys = [run(OutputFilter(), (2.5, 1.0), 0.4 / n, n)[-1] for n in (1, 4, 40, 400)]
    for y in ys[1:]:
        assert y == pytest.approx(ys[0], abs=1e-12)
    assert ys[0][0] == pytest.approx(2.5 * (1.0 - math.exp(-2.0)), abs=1e-12)


def test_initial_condition_and_decay():
    # y(0) = 2, u = -1: y(t) = -1 + 3 exp(-t/tau).
    blk = OutputFilter(FilterParams(y0_L=2.0, y0_D=-4.0))
    for k, (yl, yd) in enumerate(run(blk, (-1.0, 0.0), 0.01, 100)):
        e = math.exp(-k * 0.01 / TAU)
        assert yl == pytest.approx(-1.0 + 3.0 * e, abs=1e-12)
        assert yd == pytest.approx(-4.0 * e, abs=1e-12)


def test_piecewise_constant_input():
    # u = 1 for 0 <= t < 0.3, then 0: y(t) = (1 - e^(-0.3/tau)) e^(-(t - 0.3)/tau) after 0.3.
    blk = OutputFilter()
    h = 0.01
    for k in range(60):
        u = (1.0, 1.0) if k < 30 else (0.0, 0.0)
        blk.step(k * h, h, u)
    y = blk.outputs(0.6, (0.0, 0.0))
    expected = (1.0 - math.exp(-0.3 / TAU)) * math.exp(-0.3 / TAU)
    assert y == pytest.approx((expected, expected), abs=1e-12)


def test_other_time_constant():
    ys = run(OutputFilter(FilterParams(tau=0.05)), (1.0, 1.0), 0.01, 10)
    assert ys[-1][0] == pytest.approx(1.0 - math.exp(-0.1 / 0.05), abs=1e-12)


def test_no_feedthrough():
    blk = OutputFilter(FilterParams(y0_L=0.7, y0_D=-0.2))
    before = blk.outputs(0.0, (0.0, 0.0))
    # changing the input before the step does not change the outputs at this point
    assert blk.outputs(0.0, (100.0, -50.0)) == before == (0.7, -0.2)
    assert all(deps == () for *_, deps in OutputFilter.OUTPUTS)
    # the step uses the held input; only then do the outputs move
    blk.step(0.0, 0.01, (100.0, -50.0))
    a = math.exp(-0.01 / TAU)
    after = blk.outputs(0.01, (0.0, 0.0))
    assert after == pytest.approx((a * 0.7 + (1 - a) * 100.0, a * -0.2 + (1 - a) * -50.0),
                                  abs=1e-12)
    assert blk.outputs(0.01, (7.0, 7.0)) == after


def test_reset_and_state_round_trip():
    blk = OutputFilter()
    run(blk, (1.0, 2.0), 0.01, 10)
    saved = blk.get_state()
    tail = run(blk, (3.0, -1.0), 0.01, 5)
    blk.set_state(saved)
    assert run(blk, (3.0, -1.0), 0.01, 5) == tail
    blk.reset()
    assert blk.outputs(0.0, (0.0, 0.0)) == (0.0, 0.0)


def test_rejects_non_positive_time_constant():
    for tau in (0.0, -0.2):
        with pytest.raises(ValueError, match="tau"):
            OutputFilter(FilterParams(tau=tau))
