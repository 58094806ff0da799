"""The virtual vehicle (controllers.virtual_vehicle) against closed forms of its time law and
its path, a natural cubic spline written out here by hand, and scipy's CubicSpline.

Time law: tau = t / T_travel clipped to [0, 1], s = 10 tau^3 - 15 tau^4 + 6 tau^5,
ds/dt = 30 tau^2 (1 - tau)^2 / T_travel. Path: a cubic spline P(u) through the via points over
the chord-length parameter u in [0, 1] (natural for three or more points, the chord for
two). Outputs: P(s), the heading atan2(P'_y, P'_x) and v* = P'(s) ds/dt.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from controllers.virtual_vehicle import VehicleParams, VirtualVehicle

# Scenario I's via points (testbench/scenarios/scenario_I.toml), six segments.
SCENARIO_PTS = [(2.0, 4.5), (1.4, 3.7), (1.3, 2.7), (1.9, 1.9), (3.0, 1.5), (3.8, 0.8),
                (4.5, 0.5)]


def vehicle(pts, T=30.0) -> VirtualVehicle:
    text = "; ".join(f"{x!r} {y!r}" for x, y in pts)
    return VirtualVehicle(VehicleParams(waypoints=text, T_travel=T))


def s_law(t: float, T: float) -> tuple[float, float]:
    """s and ds/dt of the quintic rest-to-rest law, expanded (not in Horner form)."""
    tau = min(max(t / T, 0.0), 1.0)
    s = 10.0 * tau**3 - 15.0 * tau**4 + 6.0 * tau**5
    s_dot = (30.0 * tau**2 - 60.0 * tau**3 + 30.0 * tau**4) / T
    return s, s_dot


def natural_spline(pts, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Second implementation: natural cubic spline in the second-derivative (M) form,
    M_0 = M_n = 0, h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1}
    = 6 ((y_{i+1} - y_i)/h_i - (y_i - y_{i-1})/h_{i-1}); returns P(s) and P'(s)."""
    y = np.array(pts, dtype=float)
    n = len(y) - 1
    chord = [math.dist(y[i], y[i + 1]) for i in range(n)]
    u = np.array([0.0] + [sum(chord[:i + 1]) for i in range(n)]) / sum(chord)
    h = np.diff(u)
    m = np.zeros((n + 1, 2))
    if n > 1:
        a = np.zeros((n - 1, n - 1))
        rhs = np.zeros((n - 1, 2))
        for k, i in enumerate(range(1, n)):
            a[k, k] = 2.0 * (h[i - 1] + h[i])
            if k > 0:
                a[k, k - 1] = h[i - 1]
            if k < n - 2:
                a[k, k + 1] = h[i]
            rhs[k] = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1])
        m[1:n] = np.linalg.solve(a, rhs)
    i = min(max(int(np.searchsorted(u, s, side="right")) - 1, 0), n - 1)
    hi, left, right = h[i], u[i + 1] - s, s - u[i]
    ci = y[i] / hi - m[i] * hi / 6.0
    cj = y[i + 1] / hi - m[i + 1] * hi / 6.0
    p = m[i] * left**3 / (6 * hi) + m[i + 1] * right**3 / (6 * hi) + ci * left + cj * right
    dp = -m[i] * left**2 / (2 * hi) + m[i + 1] * right**2 / (2 * hi) - ci + cj
    return p, dp


def expected(pts, t: float, T: float) -> tuple[float, ...]:
    s, s_dot = s_law(t, T)
    p, dp = natural_spline(pts, s)
    return (p[0], p[1], math.atan2(dp[1], dp[0]), dp[0] * s_dot, dp[1] * s_dot)


def close(x, abs=1e-12):
    return pytest.approx(x, rel=0.0, abs=abs)


# ----------------------------------------------------------------------- time law

@pytest.mark.parametrize(("tau", "s", "s_dot_T"), [
    (0.0, 0.0, 0.0),
    (0.2, 0.05792, 0.768),       # 10/125 - 15/625 + 6/3125; 30 * 0.04 * 0.64
    (0.5, 0.5, 1.875),           # 10/8 - 15/16 + 6/32; 30 / 16
    (0.75, 0.896484375, 1.0546875),  # 270/64 - 1215/256 + 1458/1024; 30 * 9/16 * 1/16
    (1.0, 1.0, 0.0),
])
def test_time_law_on_the_default_straight_line(tau, s, s_dot_T):
    # Two via points: the path is the chord P0 + u (P1 - P0), P0 = (2, 4.5), D = (2.5, -4);
    # the heading is atan2(-4, 2.5) throughout, v* = D ds/dt, T_travel = 30 s.
    out = VirtualVehicle().outputs(30.0 * tau)
    assert out == close((2.0 + 2.5 * s, 4.5 - 4.0 * s, math.atan2(-4.0, 2.5),
                         2.5 * s_dot_T / 30.0, -4.0 * s_dot_T / 30.0, 0.0))


def test_default_is_the_papers_start_and_goal():
    p = VehicleParams()
    assert (p.waypoints, p.T_travel) == ("2.0 4.5; 4.5 0.5", 30.0)
    assert VirtualVehicle().outputs(0.0)[:2] == (2.0, 4.5)
    assert VirtualVehicle().outputs(30.0)[:2] == close((4.5, 0.5))


def test_time_law_scales_with_T_travel():
    # The same path with T_travel = 12.5 s: at t = 6.25 s (tau = 1/2) s = 1/2 and
    # ds/dt = 1.875 / 12.5 = 0.15; at t = 2.5 s (tau = 0.2) s = 0.05792, ds/dt = 0.768/12.5.
    vv = vehicle([(0.0, 0.0), (3.0, 4.0)], T=12.5)
    assert vv.outputs(6.25) == close((1.5, 2.0, math.atan2(4.0, 3.0), 0.45, 0.6, 0.0))
    assert vv.outputs(2.5) == close((3.0 * 0.05792, 4.0 * 0.05792, math.atan2(4.0, 3.0),
                                     3.0 * 0.768 / 12.5, 4.0 * 0.768 / 12.5, 0.0))


@pytest.mark.parametrize("t", [30.0, 30.01, 45.0, 60.0, 1.0e6])
def test_rest_phase_after_T_travel(t):
    # At and after T_travel: at the goal, at rest, still heading along the path's end.
    assert VirtualVehicle().outputs(t) == close((4.5, 0.5, math.atan2(-4.0, 2.5), 0.0, 0.0, 0.0))


@pytest.mark.parametrize("t", [-5.0, -0.01, 0.0])
def test_before_the_start_at_rest_on_the_first_via_point(t):
    assert VirtualVehicle().outputs(t) == close((2.0, 4.5, math.atan2(-4.0, 2.5), 0.0, 0.0, 0.0))


def test_two_points_are_the_chord_to_the_last_bit():
    # Two via points: the path is the straight chord, so the heading is one and the same
    # float at every time (a cubic fitted with end conditions of its own would carry
    # curvature terms of round-off size and let phi* wobble in the last bits).
    vv = vehicle([(1.85, 4.3), (4.5, 0.5)])
    phi = math.atan2(0.5 - 4.3, 4.5 - 1.85)
    for k in range(301):
        assert vv.outputs(0.1 * k)[2] == phi
    assert tuple(vv.spline.c[0, 0]) == (0.0, 0.0) and tuple(vv.spline.c[1, 0]) == (0.0, 0.0)


# ---------------------------------------------------------------- spline by hand

# Three via points (0, 0), (0.3, 0.4), (0.8, 0.4): chords 0.5 and 0.5, knots u = 0, 1/2, 1
# (h = 1/2). Natural: M_0 = M_2 = 0, M_1 = 3 ((y2 - y1)/h - (y1 - y0)/h) / (h0 + h1),
# x: M_1 = 3 (1.0 - 0.6) = 1.2; y: M_1 = 3 (0 - 0.8) = -2.4.
# P'(0) = (y1 - y0)/h - M_1 h/6 = (0.6 - 0.1, 0.8 + 0.2) = (0.5, 1.0);
# P'(1/2) = (y1 - y0)/h + M_1 h/3 = (0.6 + 0.2, 0.8 - 0.4) = (0.8, 0.4);
# P'(1) = (y2 - y1)/h + M_1 h/6 = (1.0 + 0.1, 0.0 - 0.2) = (1.1, -0.2).
# At u = 1/4 (middle of the first segment):
# P = M_1 (1/4)^3/(6h) + (y1/h - M_1 h/6)(1/4)
#   x: 1.2/192 + (0.6 - 0.1)/4 = 0.00625 + 0.125 = 0.13125
#   y: -2.4/192 + (0.8 + 0.2)/4 = -0.0125 + 0.25 = 0.2375
# P' = M_1 (1/4)^2/(2h) + (y1 - y0)/h - M_1 h/6: x: 0.075 + 0.5 = 0.575, y: -0.15 + 1.0 = 0.85.
THREE = [(0.0, 0.0), (0.3, 0.4), (0.8, 0.4)]


def test_three_points_natural_spline_by_hand():
    T = 20.0
    vv = vehicle(THREE, T)
    # Mid-time: s = 1/2 is the middle via point, v* = P'(1/2) * 1.875 / T.
    assert vv.outputs(10.0)[:5] == close((0.3, 0.4, math.atan2(0.4, 0.8), 0.8 * 1.875 / T,
                                      0.4 * 1.875 / T))
    # Start and goal: the natural end tangents.
    assert vv.outputs(0.0)[:5] == close((0.0, 0.0, math.atan2(1.0, 0.5), 0.0, 0.0))
    assert vv.outputs(T)[:5] == close((0.8, 0.4, math.atan2(-0.2, 1.1), 0.0, 0.0))
    assert vv.outputs(2.0 * T)[:5] == close((0.8, 0.4, math.atan2(-0.2, 1.1), 0.0, 0.0))


def test_three_points_between_knots_by_hand():
    # Time at which s = 1/4: solve 10 tau^3 - 15 tau^4 + 6 tau^5 = 1/4 by bisection.
    T = 20.0
    lo, hi = 0.0, 0.5
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if s_law(mid, 1.0)[0] < 0.25 else (lo, mid)
    t = lo * T
    s_dot = s_law(t, T)[1]
    assert vehicle(THREE, T).outputs(t)[:5] == close(
        (0.13125, 0.2375, math.atan2(0.85, 0.575), 0.575 * s_dot, 0.85 * s_dot), abs=1e-11)


def test_three_points_second_segment_by_hand():
    # u = 3/4 (middle of the second segment, M_2 = 0):
    # P = M_1 (1/4)^3/(6h) + (y1/h - M_1 h/6)(1/4) + (y2/h)(1/4)
    #   x: 1.2/192 + (0.6 - 0.1)/4 + 1.6/4 = 0.00625 + 0.125 + 0.4 = 0.53125
    #   y: -2.4/192 + (0.8 + 0.2)/4 + 0.8/4 = -0.0125 + 0.25 + 0.2 = 0.4375
    # P' = -M_1 (1/4)^2/(2h) - (y1/h - M_1 h/6) + y2/h: x: -0.075 - 0.5 + 1.6 = 1.025,
    #   y: 0.15 - 1.0 + 0.8 = -0.05.
    T = 20.0
    lo, hi = 0.5, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if s_law(mid, 1.0)[0] < 0.75 else (lo, mid)
    t = lo * T
    s_dot = s_law(t, T)[1]
    assert vehicle(THREE, T).outputs(t)[:5] == close(
        (0.53125, 0.4375, math.atan2(-0.05, 1.025), 1.025 * s_dot, -0.05 * s_dot), abs=1e-11)


def test_hand_spline_reproduces_the_hand_numbers():
    # The M-form implementation above against the worked three-point case.
    p, dp = natural_spline(THREE, 0.25)
    assert tuple(p) == close((0.13125, 0.2375)) and tuple(dp) == close((0.575, 0.85))
    p, dp = natural_spline(THREE, 0.75)
    assert tuple(p) == close((0.53125, 0.4375)) and tuple(dp) == close((1.025, -0.05))


# ------------------------------------------------------ many points, two oracles

TIMES = [-1.0] + [0.37 * k for k in range(82)] + [30.0, 31.0, 100.0]


@pytest.mark.parametrize("pts", [SCENARIO_PTS, [(0.0, 0.0), (1.0, 2.0), (3.0, 2.5), (2.0, 0.5)]])
def test_path_equals_the_hand_natural_spline(pts):
    vv = vehicle(pts)
    for t in TIMES:
        assert vv.outputs(t)[:5] == close(expected(pts, t, 30.0)), t


@pytest.mark.parametrize("pts", [SCENARIO_PTS, THREE, [(0.0, 0.0), (3.0, 4.0)]])
def test_fast_evaluation_equals_scipy(pts):
    """The block evaluates its spline by Horner on scipy's coefficients; it must equal
    scipy's own CubicSpline.__call__ (position and first derivative) to 1e-12."""
    y = np.array(pts)
    chord = np.hypot(*np.diff(y, axis=0).T)
    u = np.concatenate(([0.0], np.cumsum(chord))) / chord.sum()
    ref = CubicSpline(u, y, bc_type="natural" if len(y) > 2 else "not-a-knot")
    T = 30.0
    vv = vehicle(pts, T)
    for t in TIMES + [T * float(k) for k in np.linspace(0.0, 1.0, 501)]:
        s, s_dot = s_law(t, T)
        p, dp = ref(s), ref(s, 1)
        want = (p[0], p[1], math.atan2(dp[1], dp[0]), dp[0] * s_dot, dp[1] * s_dot)
        assert vv.outputs(t)[:5] == close(want), t
        # and the block's own fitted spline agrees with the one built here
        assert tuple(vv.spline(s)) == close(tuple(p))


def test_via_points_are_passed_in_order():
    # Each via point is reached at the time where s equals its chord parameter.
    vv = vehicle(SCENARIO_PTS)
    y = np.array(SCENARIO_PTS)
    chord = np.hypot(*np.diff(y, axis=0).T)
    u = np.concatenate(([0.0], np.cumsum(chord))) / chord.sum()
    for uk, pk in zip(u, y):
        lo, hi = 0.0, 1.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if s_law(mid, 1.0)[0] < uk else (lo, mid)
        assert vv.outputs(30.0 * lo)[:2] == close(tuple(pk), abs=1e-9)


# ----------------------------------------------------------- input validation

def test_waypoints_need_two_points():
    with pytest.raises(ValueError, match="^VehicleParams.waypoints: needs at least two via "
                                         "points$"):
        vehicle([(1.0, 1.0)])


def test_waypoints_must_not_repeat():
    with pytest.raises(ValueError, match="^VehicleParams.waypoints: two consecutive via "
                                         "points coincide$"):
        vehicle([(0.0, 0.0), (1.0, 1.0), (1.0, 1.0), (2.0, 0.0)])


def test_waypoints_need_pairs():
    with pytest.raises(ValueError, match="^VehicleParams.waypoints: '1 2 3' needs 2 numbers$"):
        VirtualVehicle(VehicleParams(waypoints="0 0; 1 2 3"))


def test_travel_time_must_be_positive():
    with pytest.raises(ValueError, match="T_travel"):
        VirtualVehicle(VehicleParams(T_travel=0.0))


def test_stateless():
    vv = vehicle(THREE)
    before = vv.outputs(7.0)
    vv.step(0.0, 0.01)
    vv.set_state(vv.get_state())
    vv.reset()
    assert vv.get_state() == {} and vv.outputs(7.0) == before
