"""Eq. 2-8 of the paper, the saturation and the obstacle sensor on hand-computed cases.

Parameters are the paper's: Kp = 6, Ti = 0.5, k = 10, d0 = 0.05 m, a_v = 66.68,
a_phi = 9.335, T_s = 0.01 s; K_v = K_omega = 15; K_Delta = 13.5; K1_min = 0.4,
K2_max = 0.6, d_c = 0.45 m; robot body radius b = 0.15 m; wheel limit 15 rad/s.
"""

from __future__ import annotations

import math

import pytest

from controllers.combiner import CcParams, Combiner
from controllers.fuzzy_ttc import FlcParams, FuzzyTtc
from controllers.oac import Oac, OacParams
from controllers.pi_ttc import PiParams, PiTtc
from plant.obstacle_sensor import ObstacleSensor, SensorParams, obstacle_centres, parse_obstacles
from plant.saturation import Saturation, SaturationParams

A_V, A_PHI, TS = 66.68, 9.335, 0.01


def pi_u(ref=(0.0, 0.0), phi_ref=0.0, v_ref=(0.0, 0.0), pos=(0.0, 0.0), phi=0.0):
    return (ref[0], ref[1], phi_ref, v_ref[0], v_ref[1], pos[0], pos[1], phi)


def approx(x, rel=1e-12, abs=1e-9):
    return pytest.approx(x, rel=rel, abs=abs)


# ----------------------------------------------------------------- PI: eq. 2, 3, 4

def test_pi_defaults_are_the_papers():
    p = PiParams()
    assert (p.Kp, p.Ti, p.k, p.d0, p.a_v, p.a_phi) == (6.0, 0.5, 10.0, 0.05, 66.68, 9.335)


def test_pi_dead_zone_at_rest_aligns_heading():
    # v* = 0 -> d = d0 = 0.05; |e| = hypot(0.02, 0.03) = 0.036 <= d: no correction,
    # dphi = (phi* - phi) / T_s = (0.3 - 0.1) / 0.01 = 20 rad/s, |v_z| = |v*| = 0.
    wl, wd = PiTtc().outputs(0.0, pi_u(ref=(1.02, 2.03), phi_ref=0.3, pos=(1.0, 2.0), phi=0.1))
    assert wl == approx(-A_PHI * 20.0) and wd == approx(A_PHI * 20.0)
    assert wl == approx(-186.7) and wd == approx(186.7)


def test_pi_dead_zone_boundary_belongs_to_the_dead_zone():
    # |e| = d exactly (binary-exact 3-4-5 triangle, d0 = 0.625): the "<= d" case of eq. 2/4.
    pi = PiTtc(PiParams(d0=0.625))
    wl, wd = pi.outputs(0.0, pi_u(ref=(0.375, 0.5), phi_ref=0.3, phi=0.1))
    assert wl == approx(-A_PHI * 20.0) and wd == approx(A_PHI * 20.0)
    # just outside: factor (|e| - d)/|e| is tiny, v_z = Kp (|e|-d)/|e| e, heading from v_z.
    wl, wd = pi.outputs(0.0, pi_u(ref=(0.375, 0.5000001), phi_ref=0.3, phi=0.1))
    dphi = (math.atan2(0.5000001, 0.375) - 0.1) / TS
    assert wl + wd == approx(2.0 * A_V * 6.0 * (math.hypot(0.375, 0.5000001) - 0.625),
                             rel=1e-6, abs=1e-12)
    assert wd - wl == approx(2.0 * A_PHI * dphi)


def test_pi_dead_zone_shrinks_with_desired_speed():
    # |v*| = 0.2 m/s: |v*|/k = 0.02 < d0 -> d = 0.05 - 0.02 = 0.03.
    # |e| = 0.025 <= 0.03: inside, v_z = v*, |v_z| = 0.2, dphi = (0.5 - 0.4) / 0.01 = 10.
    u = pi_u(ref=(0.0, 0.025), phi_ref=0.5, v_ref=(0.2, 0.0), phi=0.4)
    wl, wd = PiTtc().outputs(0.0, u)
    assert wl == approx(A_V * 0.2 - A_PHI * 10.0) and wd == approx(A_V * 0.2 + A_PHI * 10.0)
    assert wl == approx(13.336 - 93.35) and wd == approx(13.336 + 93.35)
    # |e| = 0.035 > 0.03: outside, although it would be inside at rest (d0 = 0.05).
    # gain = 6 (0.035 - 0.03) / 0.035 = 6/7; v_z = (0.2, 0.035 * 6/7) = (0.2, 0.03).
    u = pi_u(ref=(0.0, 0.035), phi_ref=0.5, v_ref=(0.2, 0.0), phi=0.4)
    wl, wd = PiTtc().outputs(0.0, u)
    speed = math.hypot(0.2, 0.03)
    dphi = (math.atan2(0.03, 0.2) - 0.4) / TS
    assert wl == approx(A_V * speed - A_PHI * dphi) and wd == approx(A_V * speed + A_PHI * dphi)


def test_pi_dead_zone_vanishes_above_k_d0():
    # |v*| = hypot(0.6, 0.8) = 1 m/s: |v*|/k = 0.1 > d0 -> d = 0.05 - min(0.05, 0.1) = 0.
    # With e = 0 exactly (|e| <= d = 0) the heading is aligned: dphi = (0.9 - 1.0) / 0.01.
    u = pi_u(ref=(1.0, 1.0), phi_ref=0.9, v_ref=(0.6, 0.8), pos=(1.0, 1.0), phi=1.0)
    wl, wd = PiTtc().outputs(0.0, u)
    assert wl == approx(A_V * 1.0 + A_PHI * 10.0) and wd == approx(A_V * 1.0 - A_PHI * 10.0)
    # Any error, however small, is now corrected: |e| = 0.001 > 0 -> gain = Kp (factor 1).
    u = pi_u(ref=(1.0, 1.001), phi_ref=0.9, v_ref=(0.6, 0.8), pos=(1.0, 1.0), phi=1.0)
    wl, wd = PiTtc().outputs(0.0, u)
    vz = (0.6, 0.8 + 6.0 * 0.001)
    speed, dphi = math.hypot(*vz), (math.atan2(vz[1], vz[0]) - 1.0) / TS
    assert wl == approx(A_V * speed - A_PHI * dphi) and wd == approx(A_V * speed + A_PHI * dphi)


def test_pi_outside_dead_zone_factor():
    # v* = 0, d = 0.05; e = (0.3, 0.4), |e| = 0.5: factor (0.5 - 0.05)/0.5 = 0.9, gain 5.4,
    # v_z = 5.4 (0.3, 0.4) = (1.62, 2.16), |v_z| = 2.7, phi_z = atan2(4, 3).
    wl, wd = PiTtc().outputs(0.0, pi_u(ref=(0.3, 0.4), phi_ref=2.0))
    dphi = math.atan2(4.0, 3.0) / TS
    assert wl == approx(A_V * 2.7 - A_PHI * dphi) and wd == approx(A_V * 2.7 + A_PHI * dphi)
    assert wl == approx(180.036 - 9.335 * 92.72952180016122)


def test_pi_integral_after_three_steps():
    pi = PiTtc()
    u = pi_u(ref=(0.3, 0.4), phi_ref=2.0)
    for k in range(3):
        pi.step(k * TS, TS, u)
    # e_zi = 3 * 0.01 * (0.3, 0.4) = (0.009, 0.012); e + e_zi / Ti = (0.318, 0.424);
    # v_z = 5.4 (0.318, 0.424) = (1.7172, 2.2896), |v_z| = 5.4 * 0.53 = 2.862.
    assert pi.get_state()["ezi"] == approx([0.009, 0.012], abs=1e-15)
    wl, wd = pi.outputs(3 * TS, u)
    dphi = math.atan2(0.424, 0.318) / TS
    assert wl == approx(A_V * 2.862 - A_PHI * dphi) and wd == approx(A_V * 2.862 + A_PHI * dphi)
    # reset() clears the integral.
    pi.reset()
    assert pi.get_state()["ezi"] == [0.0, 0.0]


def test_pi_integral_changes_outputs_only_through_eq2():
    # Integral pointing against the error: e = (0.5, 0), e_zi = (-0.1, 0) after 20 steps of
    # e = (-0.5, 0): e + e_zi/Ti = (0.5 - 0.2, 0) = (0.3, 0); gain 6 * 0.45/0.5 = 5.4.
    pi = PiTtc()
    for k in range(20):
        pi.step(k * TS, TS, pi_u(ref=(-0.5, 0.0)))
    wl, wd = pi.outputs(0.2, pi_u(ref=(0.5, 0.0)))
    assert wl == approx(A_V * 5.4 * 0.3) and wd == approx(A_V * 5.4 * 0.3)


def test_pi_integral_uses_the_measured_position_on_both_axes():
    # Robot at (1.0, 2.0) heading 0.7 (three different numbers in x, y, phi), reference
    # (1.3, 2.4): e = (0.3, 0.4). After three steps e_zi = 3 * 0.01 * (0.3, 0.4) =
    # (0.009, 0.012); e + e_zi/Ti = (0.318, 0.424); gain 5.4; |v_z| = 5.4 * 0.53 = 2.862;
    # phi_z = atan2(0.424, 0.318) = atan2(4, 3).
    pi = PiTtc()
    u = pi_u(ref=(1.3, 2.4), phi_ref=2.0, pos=(1.0, 2.0), phi=0.7)
    for k in range(3):
        pi.step(k * TS, TS, u)
    assert pi.get_state()["ezi"] == approx([0.009, 0.012], abs=1e-15)
    wl, wd = pi.outputs(3 * TS, u)
    dphi = (math.atan2(4.0, 3.0) - 0.7) / TS
    assert wl == approx(A_V * 2.862 - A_PHI * dphi) and wd == approx(A_V * 2.862 + A_PHI * dphi)


def test_pi_integral_follows_a_moving_robot():
    # e_zi = sum_k (r_k - p_k) T_s with reference and robot both moving, on each axis
    # separately: reference x_k* = 2 + 0.1 k, y_k* = -1; robot x_k = 2, y_k = -1 - 0.2 k
    # (phi = 3, never an error term). After 4 steps:
    # e_zi,x = 0.01 * 0.1 * (0 + 1 + 2 + 3) = 0.006, e_zi,y = 0.01 * 0.2 * 6 = 0.012.
    pi = PiTtc()
    for k in range(4):
        pi.step(k * TS, TS, pi_u(ref=(2.0 + 0.1 * k, -1.0), pos=(2.0, -1.0 - 0.2 * k), phi=3.0))
    assert pi.get_state()["ezi"] == approx([0.006, 0.012], abs=1e-15)
    # A reference at the robot (e = 0, d = d0 = 0.05): the dead zone, the integral is unused.
    wl, wd = pi.outputs(0.04, pi_u(ref=(2.0, -1.0), pos=(2.0, -1.0), phi=3.0))
    assert wl == approx(A_PHI * 300.0) and wd == approx(-A_PHI * 300.0)


def test_pi_state_round_trip():
    a = PiTtc()
    for k in range(5):
        a.step(k * TS, TS, pi_u(ref=(0.3 * k, 1.0), pos=(0.1, 0.2 * k), phi=0.4))
    # e_zi = 0.01 * (sum(0.3 k - 0.1), sum(1 - 0.2 k)) over k = 0..4 = 0.01 * (2.5, 3.0)
    saved = a.get_state()
    b = PiTtc()
    b.set_state(saved)
    assert b.get_state() == saved == {"ezi": approx([0.025, 0.03], abs=1e-15)}
    u = pi_u(ref=(1.0, 1.5), phi_ref=0.2, pos=(0.5, 0.5), phi=0.1)
    assert b.outputs(0.05, u) == a.outputs(0.05, u)
    b.step(0.05, TS, u)
    a.step(0.05, TS, u)
    assert b.get_state() == a.get_state()


def test_pi_dead_zone_uses_both_components_of_the_desired_speed():
    # v* = (0, 0.2): |v*| = 0.2, d = 0.05 - 0.02 = 0.03 as for v* = (0.2, 0).
    # e = (0.035, 0): outside, gain = 6 (0.035 - 0.03)/0.035 = 6/7, v_z = (0.03, 0.2).
    u = pi_u(ref=(0.035, 0.0), phi_ref=0.5, v_ref=(0.0, 0.2), phi=0.4)
    wl, wd = PiTtc().outputs(0.0, u)
    speed, dphi = math.hypot(0.03, 0.2), (math.atan2(0.2, 0.03) - 0.4) / TS
    assert wl == approx(A_V * speed - A_PHI * dphi) and wd == approx(A_V * speed + A_PHI * dphi)
    # v* = (0.12, 0.16), |v*| = 0.2 again: e = (0, 0.025) is inside (0.025 <= 0.03).
    u = pi_u(ref=(0.0, 0.025), phi_ref=0.5, v_ref=(0.12, 0.16), phi=0.4)
    wl, wd = PiTtc().outputs(0.0, u)
    assert wl == approx(A_V * 0.2 - A_PHI * 10.0) and wd == approx(A_V * 0.2 + A_PHI * 10.0)


def test_pi_heading_wraps_across_pi():
    # Dead zone: phi* - phi = (pi - 0.1) - (-pi + 0.1) = 2 pi - 0.2 -> wrapped -0.2.
    u = pi_u(phi_ref=math.pi - 0.1, phi=-math.pi + 0.1)
    wl, wd = PiTtc().outputs(0.0, u)
    assert wl == approx(A_PHI * 20.0) and wd == approx(-A_PHI * 20.0)
    # A heading many turns away counts the same: phi = 0.1 + 4 pi.
    wl, wd = PiTtc().outputs(0.0, pi_u(phi_ref=0.3, phi=0.1 + 4.0 * math.pi))
    assert wl == approx(-A_PHI * 20.0, rel=1e-9) and wd == approx(A_PHI * 20.0, rel=1e-9)
    # Outside: e = (-0.5, 0.01), phi_z = pi - atan(0.02); phi = -pi + 0.05:
    # phi_z - phi = 2 pi - atan(0.02) - 0.05 -> wrapped -(atan(0.02) + 0.05).
    e = math.hypot(-0.5, 0.01)
    gain = 6.0 * (e - 0.05) / e
    wl, wd = PiTtc().outputs(0.0, pi_u(ref=(-0.5, 0.01), phi=-math.pi + 0.05))
    dphi = -(math.atan(0.02) + 0.05) / TS
    speed = gain * e
    assert wl == approx(A_V * speed - A_PHI * dphi) and wd == approx(A_V * speed + A_PHI * dphi)


def test_pi_step_checks_step_size():
    with pytest.raises(ValueError, match="T_s"):
        PiTtc().step(0.0, 0.02, pi_u())


def test_pi_step_size_tolerance_is_relative_and_inclusive():
    # |dt - T_s| <= 1e-9 T_s is accepted (round-off of t0 + k h), beyond it is refused.
    # T_s = 1e9 / 2^36 s makes 1e-9 T_s = 2^-36 exact in binary, so the bound itself is hit.
    ts = 1e9 / 2.0**36
    pi = PiTtc(PiParams(T_s=ts))
    for dt in (ts, ts + 2.0**-36, ts - 2.0**-36):
        pi.step(0.0, dt, pi_u())
    for dt in (ts + 2.0**-35, ts - 2.0**-35, ts * (1.0 + 1e-7)):
        with pytest.raises(ValueError, match="T_s"):
            pi.step(0.0, dt, pi_u())
    # the paper's T_s = 0.01: a relative 1e-7 is refused, (k+1) h - k h is accepted.
    with pytest.raises(ValueError, match="T_s"):
        PiTtc().step(0.0, 0.01 * (1.0 + 1e-7), pi_u())
    for k in (1, 999, 3499):
        PiTtc().step(k * TS, (k + 1) * TS - k * TS, pi_u())


def test_pi_other_sampling_time():
    # eq. 4 divides by T_s: with T_s = 0.05 the heading term is 5x smaller.
    pi = PiTtc(PiParams(T_s=0.05))
    wl, wd = pi.outputs(0.0, pi_u(phi_ref=0.3, phi=0.1))
    assert wl == approx(-A_PHI * 4.0) and wd == approx(A_PHI * 4.0)


# ------------------------------------------------------------------- FLC: eq. 5

def flc_u(ref, phi_ref=0.0, pos=(0.0, 0.0), phi=0.0):
    return (ref[0], ref[1], phi_ref, pos[0], pos[1], phi)


def test_flc_single_rule_medium_ahead():
    # distance 0.3 m (M = 1), angle 0 (F = 1): rule M/F -> M/Z: v = 0.5, w = 0.
    wl, wd = FuzzyTtc().outputs(0.0, flc_u(ref=(0.3, 0.0)))
    assert wl == approx(7.5) and wd == approx(7.5)


def test_flc_single_rule_far_front_left():
    # distance 1.0 m (F = 1), angle 45 deg (FL = 1): rule F/FL -> L/HP: v = 1, w = 0.5,
    # wD = 15 + 7.5 = 22.5, wL = 15 - 7.5 = 7.5. Robot at (1, 1) heading pi/2, the virtual
    # vehicle at 135 deg in the world frame = 45 deg to the robot's left.
    ref = (1.0 + math.cos(0.75 * math.pi), 1.0 + math.sin(0.75 * math.pi))
    wl, wd = FuzzyTtc().outputs(0.0, flc_u(ref=ref, pos=(1.0, 1.0), phi=math.pi / 2))
    assert wl == approx(7.5, abs=1e-8) and wd == approx(22.5, abs=1e-8)


def test_flc_single_rule_far_behind_right():
    # distance 2 m (F), angle -120 deg (BR = 1): F/BR -> Z/FN: v = 0, w = -1 -> (15, -15).
    a = math.radians(-120.0)
    wl, wd = FuzzyTtc().outputs(0.0, flc_u(ref=(2.0 * math.cos(a), 2.0 * math.sin(a))))
    assert wl == approx(15.0) and wd == approx(-15.0)


def test_flc_very_close_aligns_orientation():
    # distance 0 (VC = 1), orientation 90 deg (LP = 1): VC/LP -> Z/HP: v = 0, w = 0.5.
    wl, wd = FuzzyTtc().outputs(0.0, flc_u(ref=(1.0, 1.0), phi_ref=math.pi / 2, pos=(1.0, 1.0)))
    assert wl == approx(-7.5) and wd == approx(7.5)
    # Orientation wraps: phi* - phi = 0.25 pi - (-1.75 pi) = 2 pi -> 0 (S): Z/Z.
    wl, wd = FuzzyTtc().outputs(0.0, flc_u(ref=(1.0, 1.0), phi_ref=0.25 * math.pi,
                                           pos=(1.0, 1.0), phi=-1.75 * math.pi))
    assert wl == approx(0.0) and wd == approx(0.0)


def test_flc_two_rules_blend():
    # distance 0.2: N = 0.5, M = 0.5; angle 0: F = 1. N/F -> S/Z (0.25), M/F -> M/Z (0.5):
    # v = (0.5 * 0.25 + 0.5 * 0.5) / 1 = 0.375 -> wL = wD = 5.625.
    wl, wd = FuzzyTtc().outputs(0.0, flc_u(ref=(0.2, 0.0)))
    assert wl == approx(5.625) and wd == approx(5.625)


def test_flc_gains_scale_eq5():
    # K_v = 10, K_omega = 20 at the F/FL cell (v = 1, w = 0.5): wD = 20, wL = 0.
    blk = FuzzyTtc(FlcParams(K_v=10.0, K_omega=20.0))
    ref = (math.cos(math.pi / 4), math.sin(math.pi / 4))
    wl, wd = blk.outputs(0.0, flc_u(ref=ref))
    assert wl == approx(0.0, abs=1e-8) and wd == approx(20.0, abs=1e-8)


# ------------------------------------------------------------------- OAC: eq. 6

def test_oac_contact_right():
    # gap 0 (N = 1), bearing -90 deg (R = 1): N/R -> HP = 0.5: dw = 13.5 * 0.5.
    assert Oac().outputs(0.0, (0.0, -math.pi / 2)) == approx((6.75,))
    # The same bearing given as +270 deg.
    assert Oac().outputs(0.0, (0.0, 1.5 * math.pi)) == approx((6.75,))


def test_oac_half_near_is_half_as_strong():
    # gap 0.225 m: N = 0.5, not N = 0.5 (silent rule, Z): dw = 13.5 * (0.5 * 0.5) / 1.
    assert Oac().outputs(0.0, (0.225, -math.pi / 2)) == approx((3.375,))


def test_oac_front_left_blend():
    # gap 0, bearing 45 deg: FL = L = 0.5 -> (0.5 * -1 + 0.5 * -0.5) = -0.75 -> -10.125.
    assert Oac().outputs(0.0, (0.0, math.pi / 4)) == approx((-10.125,))


def test_oac_strongest_ahead():
    # Just right of dead ahead (FR ~ 1): FP -> +13.5; dead ahead counts as FL: FN -> -13.5.
    assert Oac().outputs(0.0, (0.0, -1e-9)) == approx((13.5,), abs=1e-6)
    assert Oac().outputs(0.0, (0.0, 0.0)) == approx((-13.5,))


def test_oac_silent_far_away():
    for gap in (0.45, 0.5, 1.0, 20.0, 1.0e6):
        for bearing in (-math.pi, -1.0, 0.0, 0.7, 3.0):
            assert Oac().outputs(0.0, (gap, bearing)) == (0.0,)


def test_oac_gain():
    assert Oac(OacParams(K_Delta=2.0)).outputs(0.0, (0.0, -math.pi / 2)) == approx((1.0,))


# --------------------------------------------------------------- CC: eq. 7 and 8

@pytest.mark.parametrize(("d", "k1", "k2"), [
    (0.0, 0.4, 0.6),              # K1 = K1_min, K2 = K2_max
    (0.225, 0.7, 0.3),            # d_c / 2: K1 = 0.6/0.45 * 0.225 + 0.4, K2 = 0.6 - 0.3
    (0.45, 1.0, 0.0),             # d = d_c
    (0.9, 1.0, 0.0),              # beyond d_c: clipped by min / max
    (1.0e6, 1.0, 0.0),            # nothing in sight
])
def test_combiner_weights(d, k1, k2):
    wlt, wdt, dw = 10.0, 12.0, 5.0
    wl, wd = Combiner().outputs(0.0, (wlt, wdt, dw, d))
    assert wl == approx(k1 * wlt - k2 * dw) and wd == approx(k1 * wdt + k2 * dw)


def test_combiner_by_hand():
    assert Combiner().outputs(0.0, (10.0, 12.0, 5.0, 0.0)) == approx((4.0 - 3.0, 4.8 + 3.0))
    assert Combiner().outputs(0.0, (10.0, 12.0, 5.0, 0.225)) == approx((7.0 - 1.5, 8.4 + 1.5))
    assert Combiner().outputs(0.0, (10.0, 12.0, 5.0, 0.45)) == approx((10.0, 12.0))
    # K2_max = 0 turns the avoiding action off at any distance; K1 still scales (0.4 at 0).
    cc = Combiner(CcParams(K2_max=0.0))
    assert cc.outputs(0.0, (10.0, 12.0, 5.0, 0.0)) == approx((4.0, 4.8))
    # Other d_c: d = 0.1 with d_c = 0.2 is d_c / 2 -> K1 = 0.7, K2 = 0.3.
    cc = Combiner(CcParams(d_c=0.2))
    assert cc.outputs(0.0, (10.0, 12.0, 5.0, 0.1)) == approx((5.5, 9.9))


def test_combiner_inside_obstacle_counts_as_contact():
    # A negative gap (overlap) is clamped to 0 (documented in controllers/combiner.py).
    assert Combiner().outputs(0.0, (10.0, 12.0, 5.0, -0.1)) == approx((1.0, 7.8))


# ------------------------------------------------------------------ saturation

def test_saturation_clips_each_wheel():
    sat = Saturation()
    assert sat.outputs(0.0, (20.0, -20.0)) == (15.0, -15.0)
    assert sat.outputs(0.0, (3.0, -4.5)) == (3.0, -4.5)
    assert sat.outputs(0.0, (15.0, -15.0)) == (15.0, -15.0)
    assert sat.outputs(0.0, (-1e9, 14.999)) == (-15.0, 14.999)
    assert Saturation(SaturationParams(w_max=2.0)).outputs(0.0, (3.0, 1.0)) == (2.0, 1.0)


# -------------------------------------------------------------- obstacle sensor

def sensor(text: str) -> ObstacleSensor:
    return ObstacleSensor(SensorParams(obstacles=text, b=0.15))


def test_sensor_obstacle_ahead():
    # centre (2, 0), r 0.5, robot at the origin heading 0: gap 2 - 0.5 - 0.15 = 1.35, bearing 0.
    assert sensor("2 0 0.5 0 0").outputs(0.0, (0.0, 0.0, 0.0)) == approx((1.35, 0.0))


def test_sensor_obstacle_left_and_heading():
    s = sensor("0 3 1 0 0")
    assert s.outputs(0.0, (0.0, 0.0, 0.0)) == approx((1.85, math.pi / 2))
    assert s.outputs(0.0, (0.0, 0.0, math.pi / 4)) == approx((1.85, math.pi / 4))
    # heading pi (facing -x): the obstacle at +y is on the right, -pi/2.
    assert s.outputs(0.0, (0.0, 0.0, math.pi)) == approx((1.85, -math.pi / 2))
    # heading many turns round: same bearing.
    assert s.outputs(0.0, (0.0, 0.0, 6.0 * math.pi)) == approx((1.85, math.pi / 2))


def test_sensor_obstacle_behind_wraps_to_minus_pi():
    d, bearing = sensor("-2 0 0.5 0 0").outputs(0.0, (0.0, 0.0, 0.0))
    assert d == approx(1.35) and bearing == approx(-math.pi)


def test_sensor_picks_nearest_and_reports_contact():
    s = sensor("0 3 1 0 0; 2 0 0.5 0 0; -5 -5 1 0 0")
    assert s.outputs(0.0, (0.0, 0.0, 0.0)) == approx((1.35, 0.0))
    # overlap: robot at (1.4, 0): centre distance 0.6 - 0.5 - 0.15 = -0.05.
    assert s.outputs(0.0, (1.4, 0.0, 0.0)) == approx((-0.05, 0.0))


def test_sensor_moving_obstacle():
    # starts at (5, 0) moving at (-1, 0) m/s: at t = 3 s the centre is (2, 0).
    s = sensor("5 0 0.5 -1 0")
    assert s.outputs(0.0, (0.0, 0.0, 0.0)) == approx((4.35, 0.0))
    assert s.outputs(3.0, (0.0, 0.0, 0.0)) == approx((1.35, 0.0))
    # diagonal motion: from (0, 0) at (0.3, 0.4) m/s, at t = 10 s centre (3, 4), 5 m away.
    s = sensor("0 0 0.2 0.3 0.4")
    assert s.outputs(10.0, (0.0, 0.0, 0.0)) == approx((5.0 - 0.35, math.atan2(4.0, 3.0)))
    # the nearest obstacle changes as one moves away: A static at 2 m, B passing at t = 1.
    s = sensor("2 0 0.1 0 0; 1 -1 0.1 0 1")
    assert s.outputs(1.0, (0.0, 0.0, 0.0)) == approx((0.75, 0.0))
    assert s.outputs(3.0, (0.0, 0.0, 0.0)) == approx((1.75, 0.0))


def test_sensor_nothing_in_sight():
    d, _ = sensor("").outputs(0.0, (0.0, 0.0, 0.0))
    assert d >= 1.0e6
    assert Oac().outputs(0.0, (d, 0.0)) == (0.0,)


def test_sensor_robot_away_from_the_origin():
    # Robot at (1, 2) heading 0.5; obstacle centre (4, 6), r 0.35: centre distance 5,
    # gap 5 - 0.35 - 0.15 = 4.5, bearing atan2(4, 3) - 0.5.
    s = sensor("4 6 0.35 0 0")
    assert s.outputs(0.0, (1.0, 2.0, 0.5)) == approx((4.5, math.atan2(4.0, 3.0) - 0.5))
    # Robot at (-2, 3), obstacle (-5, -1) moving (0.5, 1) m/s: at t = 2 the centre is
    # (-4, 1), offset (-2, -2): gap sqrt(8) - 0.5, bearing -3 pi/4 - (-0.25).
    s = sensor("-5 -1 0.35 0.5 1")
    d, bearing = s.outputs(2.0, (-2.0, 3.0, -0.25))
    assert d == approx(math.sqrt(8.0) - 0.5) and bearing == approx(-0.75 * math.pi + 0.25)


def test_sensor_tie_reports_the_first_listed_obstacle():
    # Two obstacles at the same gap 1.35 (ahead and to the left): the first listed wins.
    assert sensor("2 0 0.5 0 0; 0 2 0.5 0 0").outputs(0.0, (0.0, 0.0, 0.0)) == \
        approx((1.35, 0.0))
    assert sensor("0 2 0.5 0 0; 2 0 0.5 0 0").outputs(0.0, (0.0, 0.0, 0.0)) == \
        approx((1.35, math.pi / 2))


def test_sensor_default_sees_nothing():
    # No obstacles: the gap is NOTHING_IN_SIGHT_M and the bearing 0 (dead ahead).
    assert ObstacleSensor().outputs(0.0, (1.0, 2.0, 3.0)) == (1.0e6, 0.0)
    assert ObstacleSensor().params.b == 0.15


def test_obstacle_centres_move_with_constant_velocity():
    obstacles = parse_obstacles("1 2 0.3 0.5 -0.25; -1 0 0.1 0 0")
    assert obstacle_centres(obstacles, 0.0) == [(1.0, 2.0), (-1.0, 0.0)]
    assert obstacle_centres(obstacles, 4.0) == [(3.0, 1.0), (-1.0, 0.0)]  # exact in binary


def test_sensor_rejects_bad_radius():
    with pytest.raises(ValueError, match="radius"):
        sensor("1 1 -0.2 0 0")
    for text, message in (("1 1 0 0 0", "SensorParams.obstacles: radius 0.0 must be > 0"),
                          ("1 1 0.5 0 0; 2 2 -0.5 9 9",
                           "SensorParams.obstacles: radius -0.5 must be > 0"),
                          ("1 1 0.5", "SensorParams.obstacles: '1 1 0.5' needs 5 numbers")):
        with pytest.raises(ValueError) as err:
            sensor(text)
        assert str(err.value) == message
