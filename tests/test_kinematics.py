"""Eq. 1 integrated exactly (plant.diff_drive) against closed forms, and the pose noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.stats import chi2

from plant.diff_drive import DiffDrive, DiffDriveParams

R_WHEEL, B = 0.06, 0.15  # the paper: r = 6 cm, 2b = 30 cm


def robot(x0=0.5, y0=-1.0, phi0=0.3, seed=1, **kw) -> DiffDrive:
    return DiffDrive(DiffDriveParams(x0=x0, y0=y0, phi0=phi0, seed=seed, **kw))


def drive(blk: DiffDrive, wl: float, wd: float, h: float, n: int) -> tuple[float, float, float]:
    for k in range(n):
        blk.step(k * h, h, (wl, wd))
    x, y, phi, *_ = blk.outputs(n * h)
    return x, y, phi


def test_defaults_are_the_papers():
    p = DiffDriveParams()
    assert (p.r, p.b, p.x0, p.y0) == (0.06, 0.15, 1.85, 4.3)
    assert p.phi0 == -3.0 * math.pi / 4.0
    assert p.sigma_xy == 0.01 and p.sigma_phi == pytest.approx(math.radians(1.0), rel=1e-15)


def test_default_block_starts_at_the_papers_pose():
    x, y, phi, *_ = DiffDrive().outputs(0.0)
    assert (x, y, phi) == (1.85, 4.3, -3.0 * math.pi / 4.0)


def test_outputs_initial_pose_before_any_step():
    x, y, phi, *_ = robot().outputs(0.0)
    assert (x, y, phi) == (0.5, -1.0, 0.3)


def test_straight_line():
    # wL = wD = 10 rad/s: v = r * 10 = 0.6 m/s, no rotation; 2 s -> 1.2 m along phi0 = 0.3.
    x, y, phi = drive(robot(), 10.0, 10.0, 0.01, 200)
    assert phi == 0.3
    assert x == pytest.approx(0.5 + 1.2 * math.cos(0.3), abs=1e-12)
    assert y == pytest.approx(-1.0 + 1.2 * math.sin(0.3), abs=1e-12)


def test_straight_line_backwards():
    x, y, phi = drive(robot(phi0=-2.0), -5.0, -5.0, 0.05, 40)  # v = -0.3 m/s for 2 s
    assert phi == -2.0
    assert x == pytest.approx(0.5 - 0.6 * math.cos(-2.0), abs=1e-12)
    assert y == pytest.approx(-1.0 - 0.6 * math.sin(-2.0), abs=1e-12)


def test_turn_on_the_spot():
    # wL = -wD: v = 0; phi' = r (wD - wL) / (2 b) = 0.06 * 10 / 0.3 = 2 rad/s.
    blk = robot()
    for k in range(1, 301):
        blk.step((k - 1) * 0.01, 0.01, (-5.0, 5.0))
        x, y, phi, *_ = blk.outputs(k * 0.01)
        assert (x, y) == (0.5, -1.0)  # the position does not move at all
        assert phi == pytest.approx(0.3 + 2.0 * k * 0.01, abs=1e-12)
    # clockwise too, and the orientation is not wrapped (6 s at -2 rad/s = -12 rad)
    x, y, phi = drive(robot(), 5.0, -5.0, 0.01, 600)
    assert (x, y) == (0.5, -1.0) and phi == pytest.approx(0.3 - 12.0, abs=1e-12)


def circle_pose(t, x0, y0, phi0, wl, wd):
    """Closed form: v = r (wL + wD)/2, w = r (wD - wL)/(2b), R = v / w = b (wD + wL)/(wD - wL),
    centre (x0 - R sin phi0, y0 + R cos phi0)."""
    v, w = R_WHEEL * (wl + wd) / 2.0, R_WHEEL * (wd - wl) / (2.0 * B)
    rad = v / w
    assert rad == pytest.approx(B * (wd + wl) / (wd - wl), rel=1e-14)
    cx, cy = x0 - rad * math.sin(phi0), y0 + rad * math.cos(phi0)
    return cx + rad * math.sin(phi0 + w * t), cy - rad * math.cos(phi0 + w * t), phi0 + w * t


@pytest.mark.parametrize(("wl", "wd"), [(5.0, 10.0), (10.0, 5.0), (-3.0, 12.0), (14.0, 14.5)])
def test_circle(wl, wd):
    x0, y0, phi0 = 0.5, -1.0, 0.3
    w = R_WHEEL * (wd - wl) / (2.0 * B)
    period = 2.0 * math.pi / abs(w)
    n = 1000
    h = period / n
    blk = robot(x0, y0, phi0)
    rad = B * (wd + wl) / (wd - wl)
    cx, cy = x0 - rad * math.sin(phi0), y0 + rad * math.cos(phi0)
    for k in range(1, n + 1):
        blk.step((k - 1) * h, h, (wl, wd))
        x, y, phi, *_ = blk.outputs(k * h)
        if k % 50 == 0:
            ex, ey, ephi = circle_pose(k * h, x0, y0, phi0, wl, wd)
            tol = 1e-12 * max(1.0, abs(rad))
            assert x == pytest.approx(ex, abs=tol) and y == pytest.approx(ey, abs=tol)
            assert phi == pytest.approx(ephi, abs=1e-12)
            # the centre stays fixed: distance to it is R
            assert math.hypot(x - cx, y - cy) == pytest.approx(abs(rad), abs=tol)
    # back to the start after one period
    tol = 1e-12 * max(1.0, abs(rad))
    assert x == pytest.approx(x0, abs=tol) and y == pytest.approx(y0, abs=tol)
    assert phi == pytest.approx(phi0 + math.copysign(2.0 * math.pi, w), abs=1e-12)


def test_circle_radius_from_the_papers_formula():
    # wL = 5, wD = 10: R = b (wD + wL)/(wD - wL) = 0.15 * 15 / 5 = 0.45 m; one period 2 pi s.
    x, y, phi = drive(robot(0.0, 0.0, 0.0), 5.0, 10.0, 2.0 * math.pi / 4.0, 1)  # quarter
    # a quarter turn counter-clockwise from heading 0 about the centre (0, 0.45)
    assert x == pytest.approx(0.45, abs=1e-12) and y == pytest.approx(0.45, abs=1e-12)
    assert phi == pytest.approx(math.pi / 2, abs=1e-12)


@pytest.mark.parametrize(("wl", "wd"), [(10.0, 10.0), (-5.0, 5.0), (5.0, 10.0), (14.9, -3.7)])
def test_step_count_does_not_matter(wl, wd):
    a = drive(robot(), wl, wd, 0.1, 10)
    b = drive(robot(), wl, wd, 0.001, 1000)
    c = drive(robot(), wl, wd, 1.0, 1)
    for p, q in ((a, b), (a, c)):
        assert p == pytest.approx(q, abs=1e-12)


def test_piecewise_constant_wheels_match_an_ode_solver():
    """Second implementation: eq. 1 integrated numerically (DOP853, tight tolerances)
    over random piecewise-constant wheel speeds."""
    rng = np.random.default_rng(5)
    wheels = rng.uniform(-15.0, 15.0, (40, 2))
    h = 0.05
    blk = robot(1.0, 2.0, -1.0)
    state = np.array([1.0, 2.0, -1.0])

    def rhs(_t, s, wl, wd):
        c, sn = math.cos(s[2]), math.sin(s[2])
        return [R_WHEEL / 2 * c * (wl + wd), R_WHEEL / 2 * sn * (wl + wd),
                R_WHEEL / (2 * B) * (wd - wl)]

    for k, (wl, wd) in enumerate(wheels):
        blk.step(k * h, h, (float(wl), float(wd)))
        sol = solve_ivp(rhs, (0.0, h), state, method="DOP853", rtol=1e-13, atol=1e-13,
                        args=(wl, wd))
        state = sol.y[:, -1]
    x, y, phi, *_ = blk.outputs(len(wheels) * h)
    assert (x, y, phi) == pytest.approx(tuple(state), abs=1e-9)


# ----------------------------------------------------------------------- noise

def noise_samples(seed: int, n: int, moving: bool = True) -> np.ndarray:
    blk = robot(seed=seed)
    out = np.empty((n, 3))
    for k in range(n):
        x, y, phi, xm, ym, phim = blk.outputs(k * 0.01)
        out[k] = (xm - x, ym - y, phim - phi)
        blk.step(k * 0.01, 0.01, (8.0, 9.0) if moving else (0.0, 0.0))
    return out


SIGMA = np.array([0.01, 0.01, math.radians(1.0)])  # the paper: 1 cm on x, y, 1 degree on phi
ALPHA = 1e-6  # chance that a correct generator with another seed fails a bound below


def sigma_consistent(e: np.ndarray, sigma: float) -> bool:
    """Zero-mean normal samples of std sigma: sum(e^2)/sigma^2 ~ chi2(n). True if inside the
    two-sided 1 - ALPHA interval (n = 100,000: sigma known to about +-1.1 %)."""
    lo, hi = chi2.ppf([ALPHA / 2.0, 1.0 - ALPHA / 2.0], len(e))
    return bool(lo < float(np.sum(e * e)) / sigma**2 < hi)


def test_noise_statistics():
    n = 100_000
    e = noise_samples(seed=42, n=n)
    # mean within 5 standard errors (sigma / sqrt(n))
    assert np.all(np.abs(e.mean(axis=0)) < 5.0 * SIGMA / math.sqrt(n))
    for j in range(3):
        assert sigma_consistent(e[:, j], SIGMA[j])
        # the bound has the power asked of it: a sigma 3 % too large or too small fails
        assert not sigma_consistent(1.03 * e[:, j], SIGMA[j])
        assert not sigma_consistent(0.97 * e[:, j], SIGMA[j])
    # white: the three channels are uncorrelated and a sample does not predict the next
    c = np.corrcoef(e.T)
    assert np.all(np.abs(c[np.triu_indices(3, 1)]) < 5.0 / math.sqrt(n))
    for j in range(3):
        lag1 = np.corrcoef(e[:-1, j], e[1:, j])[0, 1]
        assert abs(lag1) < 5.0 / math.sqrt(n)


def test_noise_is_the_seeded_pcg64_stream():
    # The documented generator (DiffDriveParams.seed: numpy PCG64): numpy's own
    # default_rng(seed) gives the expected noise, one standard normal triple (x, y, phi) per
    # step, the first at reset, scaled by (sigma_xy, sigma_xy, sigma_phi), added to the pose.
    z = np.random.default_rng(17).standard_normal((200, 3))
    e = noise_samples(seed=17, n=200)
    assert np.allclose(e, z * SIGMA, rtol=0.0, atol=1e-15)
    # other sigmas scale the same draws
    blk = robot(seed=17, sigma_xy=0.5, sigma_phi=0.25)
    x, y, phi, xm, ym, phim = blk.outputs(0.0)
    assert (xm - x, ym - y, phim - phi) == pytest.approx(tuple(z[0] * (0.5, 0.5, 0.25)),
                                                           rel=0.0, abs=1e-15)


def test_noise_free_measurement_equals_true_pose():
    blk = robot(sigma_xy=0.0, sigma_phi=0.0)
    for k in range(10):
        x, y, phi, xm, ym, phim = blk.outputs(k * 0.01)
        assert (xm, ym, phim) == (x, y, phi)
        blk.step(k * 0.01, 0.01, (3.0, 7.0))


def test_noise_does_not_disturb_the_true_pose():
    a = drive(robot(seed=1), 5.0, 10.0, 0.01, 100)
    b = drive(robot(seed=2, sigma_xy=0.0, sigma_phi=0.0), 5.0, 10.0, 0.01, 100)
    assert a == b


def test_same_seed_identical_different_seed_different():
    a, b, c = noise_samples(3, 500), noise_samples(3, 500), noise_samples(4, 500)
    assert np.array_equal(a, b)
    assert not np.any(a == c)


def test_reading_outputs_does_not_draw_noise():
    blk1, blk2 = robot(seed=9), robot(seed=9)
    for k in range(50):
        for _ in range(3):
            blk1.outputs(k * 0.01)
        o1, o2 = blk1.outputs(k * 0.01), blk2.outputs(k * 0.01)
        assert o1 == o2
        blk1.step(k * 0.01, 0.01, (4.0, 6.0))
        blk2.step(k * 0.01, 0.01, (4.0, 6.0))


def test_reset_restarts_the_noise_sequence():
    blk = robot(seed=5)
    first = [blk.outputs(0.0)]
    for k in range(20):
        blk.step(k * 0.01, 0.01, (2.0, 3.0))
        first.append(blk.outputs((k + 1) * 0.01))
    blk.reset()
    again = [blk.outputs(0.0)]
    for k in range(20):
        blk.step(k * 0.01, 0.01, (2.0, 3.0))
        again.append(blk.outputs((k + 1) * 0.01))
    assert first == again


def test_state_round_trip_gives_identical_continuation():
    rng = np.random.default_rng(0)
    wheels = [tuple(map(float, w)) for w in rng.uniform(-15, 15, (100, 2))]
    blk = robot(seed=11)
    for k in range(50):
        blk.step(k * 0.01, 0.01, wheels[k])
    saved = blk.get_state()
    cont = []
    for k in range(50, 100):
        cont.append(blk.outputs(k * 0.01))
        blk.step(k * 0.01, 0.01, wheels[k])
    cont.append(blk.outputs(1.0))
    # a fresh block with another seed, set to the saved state, continues identically
    other = robot(seed=999)
    other.set_state(saved)
    again = []
    for k in range(50, 100):
        again.append(other.outputs(k * 0.01))
        other.step(k * 0.01, 0.01, wheels[k])
    again.append(other.outputs(1.0))
    assert cont == again
    # and the saved state was not changed by continuing the original
    blk.set_state(saved)
    assert blk.outputs(0.5) == cont[0]
