"""Kanayama et al. (1990) as the reference TTC (controllers/kanayama_ttc.py,
docs/choices.md #20): the law by hand, the new virtual-vehicle output omega_ref against a
numerical derivative of phi*, the FMU (validate-clean, fmpy master == direct bit for bit),
zero error staying near zero in the closed loop, and an initial offset decaying as the
linearised error dynamics predict. The predictions are written out here from the law's
equations (robot-frame error kinematics, eq. 1, G_F), not taken from the code's output.

Linearised about zero error at constant v_r, omega_r (e = (e_x, e_y, e_theta)):
  e_x' = omega_r e_y - K_x e_x,  e_y' = -omega_r e_x + v_r e_theta,
  e_theta' = -v_r K_y e_y - v_r K_theta e_theta.
On a straight line (omega_r = 0) the lateral pair has s^2 + v_r K_theta s + v_r^2 K_y = 0,
a double root -v_r K_theta / 2 when K_y = K_theta^2 / 4 (critical damping), so
e_y(t) = e_y0 (1 + lambda t) exp(-lambda t) from e_y(0) = e_y0, e_theta(0) = 0.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm

from controllers.kanayama_ttc import KanayamaParams, KanayamaTtc
from controllers.output_filter import FilterParams, OutputFilter
from controllers.virtual_vehicle import VehicleParams, VirtualVehicle
from testbench.loop.direct import simulate
from testbench.loop.system import build_system
from testbench.scenarios.loader import load_scenario, parse_scenario

from .fmu_support import TEST_FMU_DIR, built_fmus

R, B = 0.06, 0.15  # the paper: wheel radius, half width
P = KanayamaParams()


def _u(ref=(0.0, 0.0, 0.0), v=(0.0, 0.0), omega_ref=0.0, pose=(0.0, 0.0, 0.0)):
    return (*ref, *v, omega_ref, *pose)


def _v_omega(wl: float, wd: float) -> tuple[float, float]:
    """Eq. 1: v = r (w_L + w_D) / 2, omega = r (w_D - w_L) / (2 b)."""
    return R * (wl + wd) / 2.0, R * (wd - wl) / (2.0 * B)


# ------------------------------------------------------------------ the law by hand

def test_law_by_hand_off_the_origin():
    # Robot at (1, 2) heading 0.5 rad; reference at (1.3, 2.1), heading 0.9, v* = 0.4 m/s
    # along 0.9, omega_r = 0.2 rad/s. Robot frame: e_x = cos .5 * .3 + sin .5 * .1,
    # e_y = -sin .5 * .3 + cos .5 * .1, e_theta = 0.4.
    c, s = math.cos(0.5), math.sin(0.5)
    e_x, e_y, e_th = c * 0.3 + s * 0.1, -s * 0.3 + c * 0.1, 0.4
    v_r = 0.4
    k = KanayamaParams(K_x=1.1, K_y=2.2, K_theta=3.3)
    v = v_r * math.cos(e_th) + 1.1 * e_x
    w = 0.2 + v_r * (2.2 * e_y + 3.3 * math.sin(e_th))
    u = _u((1.3, 2.1, 0.9), (v_r * math.cos(0.9), v_r * math.sin(0.9)), 0.2, (1.0, 2.0, 0.5))
    wl, wd = KanayamaTtc(k).outputs(0.0, u)
    assert _v_omega(wl, wd) == pytest.approx((v, w), abs=1e-12)
    assert (wl, wd) == pytest.approx(((v - B * w) / R, (v + B * w) / R), abs=1e-12)


def test_on_the_reference_it_is_pure_feed_forward():
    u = _u((1.0, 1.0, 2.0), (0.3 * math.cos(2.0), 0.3 * math.sin(2.0)), 0.25,
           (1.0, 1.0, 2.0 + 2.0 * math.pi))  # heading equal modulo 2 pi
    assert _v_omega(*KanayamaTtc().outputs(0.0, u)) == pytest.approx((0.3, 0.25), abs=1e-12)


def test_default_gains_are_critically_damped_with_the_filter_at_the_design_speed():
    """docs/choices.md #20: K_y = K_theta^2 / 4; with G_F = 1/(tau s + 1) the lateral loop
    tau s^3 + s^2 + v K_theta s + v^2 K_y has a double root at v_d = 0.4 m/s (its
    discriminant is 0) and only real roots below; the longitudinal tau s^2 + s + K_x has
    its double root at K_x = 1 / (4 tau)."""
    tau, v_d = FilterParams().tau, 0.4
    assert P.K_y == pytest.approx(P.K_theta ** 2 / 4.0, rel=1e-12)
    assert 1.0 - 4.0 * tau * P.K_x == pytest.approx(0.0, abs=1e-12)
    a, b, c, d = tau, 1.0, v_d * P.K_theta, v_d ** 2 * P.K_y
    disc = (18 * a * b * c * d - 4 * b ** 3 * d + b ** 2 * c ** 2 - 4 * a * c ** 3
            - 27 * a ** 2 * d ** 2)
    assert abs(disc) < 1e-9 * b ** 2 * c ** 2
    for v in (0.1, 0.2, 0.3, 0.39):
        roots = np.roots([tau, 1.0, v * P.K_theta, v ** 2 * P.K_y])
        assert np.all(np.abs(roots.imag) < 1e-9) and np.all(roots.real < 0.0), v


# ----------------------------------------------------- omega_ref of the virtual vehicle

@pytest.mark.parametrize("pts", [[(0.0, 0.0), (0.3, 0.4), (0.8, 0.4)],
                                 [(2.0, 4.5), (1.4, 3.7), (1.3, 2.7), (1.9, 1.9), (3.0, 1.5)]])
def test_omega_ref_is_the_time_derivative_of_phi_ref(pts):
    vv = VirtualVehicle(VehicleParams(waypoints="; ".join(f"{x} {y}" for x, y in pts),
                                      T_travel=20.0))
    h = 1e-5
    for t in np.linspace(0.5, 19.5, 39):
        d = (vv.outputs(t + h)[2] - vv.outputs(t - h)[2] + math.pi) % (2 * math.pi) - math.pi
        assert vv.outputs(t)[5] == pytest.approx(d / (2 * h), abs=1e-6), t
    assert vv.outputs(0.0)[5] == 0.0 and vv.outputs(25.0)[5] == 0.0  # at rest


# ------------------------------------------------------------------ FMU and engines

@pytest.mark.slow
def test_fmu_is_validate_clean():
    from fmpy.validation import validate_fmu

    assert not validate_fmu(str(built_fmus()["KanayamaTtc"]))


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["I", "II", "III"])
def test_fmpy_master_reproduces_direct_bit_for_bit(tmp_path, scenario):
    from testbench.cosim.master import FmpyMaster
    from testbench.cosim.ssd import read_system_structure
    from testbench.loop.ssp_export import write_ssd

    built_fmus()
    system = build_system(load_scenario(scenario), "kanayama")
    ssd = write_ssd(system, TEST_FMU_DIR, tmp_path / "k.ssd")
    fmi = FmpyMaster(read_system_structure(ssd)).run()
    ref = simulate(system)
    assert sorted(fmi.names) == sorted(ref.names) and "vv.omega_ref" in ref.names
    for name in ref.names:
        np.testing.assert_array_equal(fmi[name], ref[name], err_msg=name)


# ------------------------------------------- closed loop: zero error stays near zero

def _scenario(tmp_path, waypoints, T=30.0, t_end=35.0):
    vv = VirtualVehicle(VehicleParams(waypoints="; ".join(f"{x!r} {y!r}" for x, y in waypoints),
                                      T_travel=T))
    x0, y0, phi0 = vv.outputs(0.0)[:3]
    data = {"name": "k", "t_end": t_end, "ts": 0.01, "seed": 1,
            "arena": {"x_min": -10.0, "x_max": 10.0, "y_min": -10.0, "y_max": 10.0},
            "robot": {"x0": x0, "y0": y0, "phi0_deg": math.degrees(phi0)},
            "trajectory": {"waypoints": [list(p) for p in waypoints], "T_travel": T}}
    return parse_scenario(data, tmp_path / "k.toml")


def _path_length(waypoints) -> float:
    vv = VirtualVehicle(VehicleParams(waypoints="; ".join(f"{x!r} {y!r}" for x, y in waypoints)))
    xy = np.array([vv.spline(s) for s in np.linspace(0.0, 1.0, 20001)])
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


CIRCLE = [(math.cos(a), math.sin(a)) for a in np.linspace(0.0, 1.5 * math.pi, 13)]


LINE = [(0.0, 0.0), (4.0, 3.0)]


@pytest.mark.parametrize("tau", [0.2, 1e-6], ids=["G_F", "no_filter"])
@pytest.mark.parametrize("waypoints", [LINE, CIRCLE], ids=["straight", "circle"])
def test_zero_error_stays_near_zero_without_noise(tmp_path, waypoints, tau):
    """Robot on the reference at t = 0, no noise, no obstacles. The feed-forward reaches
    the wheels late by the filter's tau plus the one step T_s its held output adds, while
    the reference accelerates (quintic time law, peak a = 5.7735 L / T^2): the linearised
    longitudinal loop settles at e_x = (tau + T_s) a / K_x. On the line that is the whole
    error (10 %); on the circle the turn rate lags too and the lateral loop adds to it
    (bound 2x, 3x without the filter where the discretisation is of the same order)."""
    sc = _scenario(tmp_path, waypoints)
    rec = simulate(build_system(sc, "kanayama", settings={
        "plant.sigma_xy": "0", "plant.sigma_phi": "0", "filter.tau": repr(tau)}))
    err = np.hypot(rec["vv.x_ref"] - rec["plant.x"], rec["vv.y_ref"] - rec["plant.y"])
    a_max = 5.7735 * _path_length(waypoints) / sc.T_travel ** 2
    predicted = (tau + sc.ts) * a_max / P.K_x
    if waypoints is LINE and tau == 0.2:
        assert np.max(err) == pytest.approx(predicted, rel=0.1)
    assert 1e-5 < np.max(err) < (2.0 if tau == 0.2 else 3.0) * predicted
    assert np.max(err) < 0.01
    if waypoints is LINE:  # at rest the longitudinal error decays to nothing
        assert err[-1] < 1e-6
    else:  # at v_r = 0 the law has no lateral authority: what is left stays, not more
        assert np.max(np.abs(rec["vv.omega_ref"])) > 0.1 and err[-1] <= np.max(err)


# --------------------------------------- an initial offset decays as predicted


def _arc(x, y, phi, v, w, h):
    """Eq. 1 integrated exactly for constant v, omega over h (written out here)."""
    if abs(w) < 1e-12:
        return x + v * h * math.cos(phi), y + v * h * math.sin(phi), phi
    return (x + v / w * (math.sin(phi + w * h) - math.sin(phi)),
            y - v / w * (math.cos(phi + w * h) - math.cos(phi)), phi + w * h)


def _track(reference, pose, t_end, h=0.001, tau=None):
    """The block against a unicycle of our own; optionally G_F on the wheels. Returns the
    robot-frame errors at each step."""
    ttc = KanayamaTtc()
    filt = OutputFilter(FilterParams(tau=tau)) if tau else None
    x, y, phi = pose
    out = []
    for k in range(round(t_end / h) + 1):
        t = k * h
        xr, yr, phr, vr, wr = reference(t)
        c, s = math.cos(phi), math.sin(phi)
        out.append((t, c * (xr - x) + s * (yr - y), -s * (xr - x) + c * (yr - y), phr - phi))
        u = (xr, yr, phr, vr * math.cos(phr), vr * math.sin(phr), wr, x, y, phi)
        wl, wd = ttc.outputs(t, u)
        if filt is not None:
            wl, wd = filt.outputs(t, ())
            filt.step(t, h, ttc.outputs(t, u))
        x, y, phi = _arc(x, y, phi, *_v_omega(wl, wd), h)
    return np.array(out)


V_R = 0.3


def _line(t):
    return V_R * t, 0.0, 0.0, V_R, 0.0


def test_lateral_offset_on_a_line_decays_with_the_double_root():
    """e_y0 = 5 cm: e_y(t) = e_y0 (1 + lambda t) e^(-lambda t), lambda = v_r K_theta / 2.
    Tolerance 2 % of e_y0: the linearisation drops terms of order e_theta^2 (e_theta
    stays below 0.1 rad) and the controller is held over h = 1 ms (lambda h = 6e-4)."""
    e = _track(_line, (0.0, -0.05, 0.0), 15.0)
    lam = V_R * P.K_theta / 2.0
    t = e[:, 0]
    want = 0.05 * (1.0 + lam * t) * np.exp(-lam * t)
    assert np.max(np.abs(e[:, 2] - want)) < 0.02 * 0.05
    assert np.max(np.abs(e[:, 3])) < 0.1
    # e_x stays (nearly) zero: it is decoupled on a line, driven only by omega e_y
    assert np.max(np.abs(e[:, 1])) < 0.02 * 0.05
    # the decay rate: log of e_y / (1 + lambda t) over the second half is -lambda
    late = t > 5.0
    slope = np.polyfit(t[late], np.log(e[late, 2] / (1.0 + lam * t[late])), 1)[0]
    assert slope == pytest.approx(-lam, rel=0.02)


def _linear(A, e0, t):
    return np.array([expm(A * tk) @ e0 for tk in t])


def test_offset_on_a_circle_follows_the_linearised_model():
    """R = 1 m at v_r = 0.3 m/s (omega_r = 0.3 rad/s), offset 5 cm outwards and 0.05 rad:
    the 3x3 linearised model e' = A e (module docstring), solved by expm."""
    radius, w_r = 1.0, V_R / 1.0

    def circle(t):
        a = w_r * t
        return radius * math.sin(a), radius * (1.0 - math.cos(a)), a, V_R, w_r

    e = _track(circle, (0.0, -0.05, 0.05), 20.0)
    A = np.array([[-P.K_x, w_r, 0.0], [-w_r, 0.0, V_R], [0.0, -V_R * P.K_y, -V_R * P.K_theta]])
    want = _linear(A, e[0, 1:], e[::100, 0])
    assert np.max(np.abs(e[::100, 1:3] - want[:, :2])) < 0.02 * 0.05
    assert np.max(np.abs(e[::100, 3] - want[:, 2])) < 0.02 * 0.05
    assert np.all(np.linalg.eigvals(A).real < 0.0)


def test_with_the_output_filter_the_offset_follows_the_cubic():
    """The chain's G_F (tau = 0.2 s) on both wheels is G_F on v and omega: the lateral
    states (e_y, e_theta, omega_f - omega_r) obey e_y' = v_r e_theta,
    e_theta' = -(omega_f - omega_r), tau (omega_f)' = -(omega_f - omega_r) + v_r (K_y e_y +
    K_theta e_theta) on a line: characteristic tau s^3 + s^2 + v_r K_theta s + v_r^2 K_y."""
    tau = FilterParams().tau
    e = _track(_line, (0.0, -0.05, 0.0), 20.0, tau=tau)
    # the filter starts at 0 rad/s while the reference already moves: start the model from
    # the loop's own state after 1 s, when the filter holds the feed-forward
    t0 = 1.0
    k0 = round(t0 / 0.001)
    A = np.array([[0.0, V_R, 0.0], [0.0, 0.0, -1.0],
                  [V_R * P.K_y / tau, V_R * P.K_theta / tau, -1.0 / tau]])
    # omega_f - omega_r at t0 from e_theta' = -(omega_f - omega_r) (central difference)
    dth = (e[k0 + 1, 3] - e[k0 - 1, 3]) / 0.002
    e0 = np.array([e[k0, 2], e[k0, 3], -dth])
    ts = e[k0::100, 0] - t0
    want = _linear(A, e0, ts)
    scale = np.max(np.abs(e[k0:, 2]))
    assert np.max(np.abs(e[k0::100, 2] - want[:, 0])) < 0.03 * scale
    assert sorted(np.linalg.eigvals(A).real) == pytest.approx(
        sorted(np.roots([tau, 1.0, V_R * P.K_theta, V_R ** 2 * P.K_y]).real), rel=1e-9)


def test_scenario_I_with_the_reference_controller_does_not_collide():
    sc = dataclasses.replace(load_scenario("I"))
    rec = simulate(build_system(sc, "kanayama"))
    from testbench.experiments.metrics import compute_metrics

    m = compute_metrics(rec, sc.obstacles, 0.15)
    assert not m.collision and m.rmse_cm < sc.acceptance_for("kanayama").max_mean_rmse_cm
