"""Linearised PI position and heading loops (eq. 2-4 through G_F and eq. 1), python-control.

Position loop, along the path, |e_z| >> d (dead zone neglected), heading aligned with phi_z,
wheels unsaturated: the robot speed is r * (w_L + w_D) / 2 = r a_v |v_z| filtered by G_F, so

    L(s) = Kp (1 + 1/(Ti s)) * r a_v / (tau s + 1) * 1/s.

Sampled at T_s the implementation is exactly (testbench/loop/direct.py, DESIGN.md section 3)

    C(z) = Kp (1 + T_s / (Ti (z - 1)))     rectangle-rule integral, outputs from inputs at t_k
    F(z) = (1 - a) / (z - a), a = e^(-T_s/tau)   exact ZOH filter, output = its state
    P(z) = r a_v T_s / (z - 1)             plant integrates the filter output held over the step

The filter output is held (not continuous) in front of the plant: F(z) P(z) has relative
degree 2, half a step more lag than the textbook ZOH of G_F(s)/s (`position_loop_zoh`).
Heading loop: phi_dot = (r/b) a_phi (phi_z - phi) / T_s through G_F, so K_h = r a_phi/(b T_s).
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.optimize import brentq


@dataclass(frozen=True)
class LoopParams:
    """The parameters the linear loops depend on (defaults: the paper and our blocks)."""

    Kp: float = 6.0
    Ti: float = 0.5
    a_v: float = 66.68
    a_phi: float = 9.335
    T_s: float = 0.01
    tau: float = 0.2
    r: float = 0.06
    b: float = 0.15
    w_max: float = 15.0

    @property
    def g(self) -> float:
        """Robot speed per unit |v_z|: r a_v (m/s per m/s)."""
        return self.r * self.a_v

    @property
    def K(self) -> float:
        """Position loop gain r a_v Kp (1/s)."""
        return self.g * self.Kp

    @property
    def a(self) -> float:
        return math.exp(-self.T_s / self.tau)

    @property
    def heading_gain_per_step(self) -> float:
        """r a_phi / b: the heading correction per step, relative to the error (1 = deadbeat)."""
        return self.r * self.a_phi / self.b

    def with_ti(self, ti: float) -> LoopParams:
        return replace(self, Ti=float(ti))

    def with_ts(self, ts: float) -> LoopParams:
        return replace(self, T_s=float(ts))


def params_from_system(system: Any) -> LoopParams:
    """LoopParams from a testbench System, so --set acts on the model and the runs alike."""
    ttc = system.component("ttc").params
    return LoopParams(Kp=ttc.Kp, Ti=ttc.Ti, a_v=ttc.a_v, a_phi=ttc.a_phi, T_s=ttc.T_s,
                      tau=system.component("filter").params.tau,
                      r=system.component("plant").params.r, b=system.component("plant").params.b,
                      w_max=system.component("sat").params.w_max)


def _control() -> Any:
    import control  # lazy: the CLI's --help and bad-input paths stay fast

    return control


# ---- loops -------------------------------------------------------------------------------

def position_loop_continuous(p: LoopParams) -> Any:
    """L(s) = K (Ti s + 1) / (Ti s^2 (tau s + 1))."""
    ct = _control()
    return ct.tf([p.K * p.Ti, p.K], [p.tau * p.Ti, p.Ti, 0.0, 0.0])


def controller_discrete(p: LoopParams) -> Any:
    ct = _control()
    return ct.tf([p.Kp * p.Ti, p.Kp * (p.T_s - p.Ti)], [p.Ti, -p.Ti], p.T_s)


def position_loop_discrete(p: LoopParams) -> Any:
    """L(z) = C(z) F(z) P(z): the implementation's exact sampled loop (module docstring)."""
    ct = _control()
    a, T = p.a, p.T_s
    fp = ct.tf([p.g * T * (1.0 - a)], np.polymul([1.0, -1.0], [1.0, -a]), T)
    return controller_discrete(p) * fp


def position_loop_zoh(p: LoopParams) -> Any:
    """Textbook comparison: C(z) times the ZOH sampling of r a_v / (s (tau s + 1))."""
    ct = _control()
    plant = ct.sample_system(ct.tf([p.g], [p.tau, 1.0, 0.0]), p.T_s, "zoh")
    return controller_discrete(p) * plant


def heading_loop_continuous(p: LoopParams) -> Any:
    """L_h(s) = K_h / (s (tau s + 1)), K_h = r a_phi / (b T_s)."""
    ct = _control()
    return ct.tf([p.heading_gain_per_step / p.T_s], [p.tau, 1.0, 0.0])


def heading_loop_discrete(p: LoopParams) -> Any:
    """L_h(z) = (r a_phi / b) (1 - a) / ((z - 1)(z - a)), same chain as the position loop."""
    ct = _control()
    a = p.a
    return ct.tf([p.heading_gain_per_step * (1.0 - a)], np.polymul([1.0, -1.0], [1.0, -a]),
                 p.T_s)


def cross_track_loop_discrete(p: LoopParams) -> Any:
    """Cross-track (lateral) error loop, the one the along-path model assumes away.

    The same PI acts on the lateral error e_y: it tilts v_z by Kp (e_y + e_yi/Ti) / |v_z| rad,
    the heading follows through the closed heading loop H(z) = L_h/(1 + L_h), and the robot,
    at speed r a_v |v_z|, moves sideways by r a_v |v_z| T_s per rad of heading per step.
    |v_z| cancels: L_y(z) = C(z) H(z) r a_v T_s / (z - 1), the gain r a_v Kp of the
    along-path loop behind the heading loop's lag (small angles, outside the dead zone)."""
    ct = _control()
    h = ct.feedback(heading_loop_discrete(p), 1)
    return controller_discrete(p) * h * ct.tf([p.g * p.T_s], [1.0, -1.0], p.T_s)


def cross_track_record(p: LoopParams) -> dict:
    """Stability of the cross-track loop at p.Ti and in the P limit (Ti -> infinity)."""
    loop = cross_track_loop_discrete(p)
    return {"a_phi": p.a_phi, "ti_s": p.Ti,
            "max_pole_radius": float(np.max(np.abs(closed_loop_poles(loop)))),
            "stable": stability_measure(loop) < 0.0,
            "stable_p_only": stability_measure(cross_track_loop_discrete(p.with_ti(1e6))) < 0.0}



def cross_track_a_phi_scan(p: LoopParams, n: int = 41) -> dict:
    """Cross-track loop at p.Ti over a_phi from 1e-3 to 2 max(a_phi, b/r) (log grid)."""
    hi = 2.0 * max(p.a_phi, p.b / p.r)
    recs = [cross_track_record(replace(p, a_phi=float(x)))
            for x in np.geomspace(1e-3, hi, n)]
    best = min(recs, key=lambda r: r["max_pole_radius"])
    return {"a_phi_min": 1e-3, "a_phi_max": hi, "n": n,
            "stable_any": any(r["stable"] for r in recs),
            "min_pole_radius": best["max_pole_radius"], "at_a_phi": best["a_phi"]}

def closed_loop_state_space(p: LoopParams) -> Any:
    """Closed position loop, inputs (x*, v*), output x, states (x, filter output, e_zi).

    Written from the step equations of the blocks, not from L(z): its eigenvalues must equal
    the closed-loop poles of L(z), and its response must equal the direct simulator's.
    """
    ct = _control()
    a, T, Kp, Ti = p.a, p.T_s, p.Kp, p.Ti
    A = [[1.0, T * p.r, 0.0],
         [-(1.0 - a) * p.a_v * Kp, a, (1.0 - a) * p.a_v * Kp / Ti],
         [-T, 0.0, 1.0]]
    B = [[0.0, 0.0], [(1.0 - a) * p.a_v * Kp, (1.0 - a) * p.a_v], [T, 0.0]]
    return ct.ss(A, B, [[1.0, 0.0, 0.0]], [[0.0, 0.0]], T)


# ---- closed form (Routh-Hurwitz / Jury) -----------------------------------------------------

def ti_crit_routh(p: LoopParams) -> float:
    """Continuous: tau Ti s^3 + Ti s^2 + K Ti s + K; Routh row s^1: Ti (K Ti - K tau)/Ti > 0,
    so Ti > tau, for every K > 0."""
    return p.tau


def ts_max_proportional(p: LoopParams) -> float:
    """Jury on (z - 1)(z - a) + K T (1 - a) (the Ti -> infinity limit): K T_s < 1."""
    return 1.0 / p.K


def a_phi_max_discrete(p: LoopParams) -> float:
    """Jury on (z - 1)(z - a) + (r a_phi / b)(1 - a): stable iff r a_phi / b < 1, any T_s."""
    return p.b / p.r


# ---- poles, stability, margins ---------------------------------------------------------------

def closed_loop_poles(loop: Any) -> np.ndarray:
    return np.asarray(_control().feedback(loop, 1).poles(), dtype=complex)


def is_discrete(loop: Any) -> bool:
    return bool(loop.dt) and loop.dt is not True


def stability_measure(loop: Any) -> float:
    """Max pole radius - 1 (discrete) or max real part (continuous): < 0 means stable.

    Roots of den + num of the SISO loop (what feedback(L, 1) computes), without building
    the closed-loop object: the bisections call this thousands of times."""
    num = np.asarray(loop.num[0][0], dtype=float)
    den = np.asarray(loop.den[0][0], dtype=float)
    poles = np.roots(np.polyadd(den, num))
    if is_discrete(loop):
        return float(np.max(np.abs(poles))) - 1.0
    return float(np.max(poles.real))


def _response(loop: Any) -> Callable[[np.ndarray], np.ndarray]:
    num = np.asarray(loop.num[0][0], dtype=float)
    den = np.asarray(loop.den[0][0], dtype=float)
    if is_discrete(loop):
        return lambda w: np.polyval(num, np.exp(1j * w * loop.dt)) / np.polyval(
            den, np.exp(1j * w * loop.dt))
    return lambda w: np.polyval(num, 1j * w) / np.polyval(den, 1j * w)


@dataclass(frozen=True)
class Margins:
    gain_margin_db: float  # inf when the phase never reaches -180 deg
    phase_margin_deg: float  # nan when |L| never crosses 1
    w_phase_crossover: float
    w_gain_crossover: float


def margins(loop: Any, n: int = 3000) -> Margins:
    """Smallest gain and phase margins, crossings refined with brentq on a dense grid.

    Checked against control.stability_margins (method 'frd', slow) in the tests; this
    version is fast enough for sweeps and does not warn for the double pole at z = 1.
    """
    resp = _response(loop)
    w_hi = (math.pi / loop.dt) * (1.0 - 1e-9) if is_discrete(loop) else 1e4
    w = np.geomspace(1e-3, w_hi, n)
    h = resp(w)
    gm_db, w_pc = math.inf, math.nan
    im = h.imag
    for i in np.nonzero(np.sign(im[:-1]) != np.sign(im[1:]))[0]:
        wc = brentq(lambda x: float(resp(np.array([x]))[0].imag), w[i], w[i + 1])
        hc = complex(resp(np.array([wc]))[0])
        if hc.real < 0 and -20.0 * math.log10(abs(hc)) < gm_db:
            gm_db, w_pc = -20.0 * math.log10(abs(hc)), wc
    pm, w_gc = math.nan, math.nan
    lm = np.log(np.abs(h))
    for i in np.nonzero(np.sign(lm[:-1]) != np.sign(lm[1:]))[0]:
        wc = brentq(lambda x: float(np.log(np.abs(resp(np.array([x]))[0]))), w[i], w[i + 1])
        ph = math.degrees(cmath.phase(complex(resp(np.array([wc]))[0])))
        cand = ph + 180.0 if ph <= 0 else ph - 180.0
        if math.isnan(pm) or cand < pm:
            pm, w_gc = cand, wc
    return Margins(gm_db, pm, w_pc, w_gc)


# ---- critical Ti -----------------------------------------------------------------------------

def ti_crit(p: LoopParams, loop_fn: Callable[[LoopParams], Any], lo: float = 1e-3,
            hi: float = 100.0, n_grid: int = 36, rtol: float = 1e-10) -> float | None:
    """Smallest Ti above which the loop is stable (up to `hi`), by bisection on the pole
    radius (discrete) or real part (continuous). None if no Ti in [lo, hi] stabilises it;
    0.0 if every Ti in the grid is stable."""
    def f(ti: float) -> float:
        return stability_measure(loop_fn(p.with_ti(ti)))

    grid = np.geomspace(lo, hi, n_grid)
    stable = np.array([f(t) < 0.0 for t in grid])
    if not stable[-1]:
        return None
    if stable.all():
        return 0.0
    i = int(np.nonzero(~stable)[0][-1])  # last unstable grid point; all above are stable
    a, b = float(grid[i]), float(grid[i + 1])
    while b - a > rtol * b:
        m = 0.5 * (a + b)
        if f(m) < 0.0:
            b = m
        else:
            a = m
    return b


# ---- sweeps ----------------------------------------------------------------------------------

def loop_record(loop: Any) -> dict:
    """Poles, stable flag and margins of one loop, as plain JSON-ready numbers."""
    poles = closed_loop_poles(loop)
    m = margins(loop)
    disc = is_discrete(loop)
    measure = float(np.max(np.abs(poles))) if disc else float(np.max(poles.real))
    return {
        "stable": bool(measure < 1.0 if disc else measure < 0.0),
        "max_pole_radius" if disc else "max_real_part": measure,
        "poles": [[float(z.real), float(z.imag)] for z in poles],
        "gain_margin_db": _finite(m.gain_margin_db),
        "phase_margin_deg": _finite(m.phase_margin_deg),
        "w_phase_crossover_rad_s": _finite(m.w_phase_crossover),
        "w_gain_crossover_rad_s": _finite(m.w_gain_crossover),
    }


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def sweep_ti(p: LoopParams, tis: Iterable[float]) -> list[dict]:
    """Per Ti: the discrete (implementation) loop at p.T_s and the continuous loop."""
    out = []
    for ti in tis:
        q = p.with_ti(ti)
        d = loop_record(position_loop_discrete(q))
        c = loop_record(position_loop_continuous(q))
        out.append({"ti_s": float(ti), "gain_margin_db": d["gain_margin_db"],
                    "phase_margin_deg": d["phase_margin_deg"], "stable": d["stable"],
                    "max_pole_radius": d["max_pole_radius"], "poles_z": d["poles"],
                    "continuous": {k: c[k] for k in ("stable", "max_real_part",
                                                     "gain_margin_db", "phase_margin_deg")}
                    | {"poles_s": c["poles"]}})
    return out


def sweep_ts(p: LoopParams, tss: Iterable[float]) -> list[dict]:
    """Per T_s: critical Ti (implementation and textbook ZOH) and the loop at p.Ti."""
    out = []
    for ts in tss:
        q = p.with_ts(ts)
        d = loop_record(position_loop_discrete(q))
        h = loop_record(heading_loop_discrete(q))
        out.append({"ts_s": float(ts), "ti_crit_discrete_s": ti_crit(q, position_loop_discrete),
                    "ti_crit_zoh_s": ti_crit(q, position_loop_zoh), "ti_s": q.Ti,
                    "stable": d["stable"], "max_pole_radius": d["max_pole_radius"],
                    "gain_margin_db": d["gain_margin_db"],
                    "phase_margin_deg": d["phase_margin_deg"],
                    "heading_max_pole_radius": h["max_pole_radius"]})
    return out


def heading_analysis(p: LoopParams) -> dict:
    """The heading loop of eq. 3-4 in continuous and discrete time (linear, unsaturated)."""
    c = loop_record(heading_loop_continuous(p))
    d = loop_record(heading_loop_discrete(p))
    k_h = p.heading_gain_per_step / p.T_s
    wn = math.sqrt(k_h / p.tau)
    zd = complex(*max(d["poles"], key=lambda z: abs(complex(*z))))
    return {
        "gain_per_step": p.heading_gain_per_step,
        "a_phi_max_discrete": a_phi_max_discrete(p),
        "continuous": c | {"K_h_per_s": k_h, "wn_rad_s": wn,
                           "damping": 1.0 / (2.0 * math.sqrt(p.tau * k_h))},
        "discrete": d | {"oscillation_rad_s": abs(math.atan2(zd.imag, zd.real)) / p.T_s,
                         "growth_per_s": math.log(abs(zd)) / p.T_s},
    }
