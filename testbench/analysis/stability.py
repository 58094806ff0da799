"""Stability analysis of the linearised PI loop against T_i and T_s, checked in the loop.

The linear models are in `stability_model.py`; this module runs the nonlinear closed
loop (the FMUs under fmpy by default, or another engine) to check their prediction and
gathers every number of `stability.json`. The command is `python -m testbench.stability`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..experiments.metrics import tracking_error_m
from ..loop.system import build_system
from ..scenarios.loader import Scenario, load_scenario
from . import stability_model as sm

# Validation: Ti at these multiples of the predicted critical value (both sides), plus the
# paper's Ti; the 10 % band around the critical value is where disagreement is allowed.
TI_FACTORS = (0.4, 0.6, 0.8, 0.95, 1.05, 1.2, 1.5, 2.0, 4.0)
BAND = 0.10
TS_SWEEP = (0.001, 0.002, 0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.035, 0.04, 0.045, 0.05)
TS_VALIDATE = (0.005, 0.01, 0.02, 0.03, 0.04, 0.05)
GAIN_FRACTIONS = (1.0, 0.8, 0.6, 0.5)
SEEDS = (1, 2, 3)
# "Observed stable" is judged while the robot moves: over the WINDOW_S seconds before the
# virtual vehicle stops (T_travel; afterwards a stable run sits in the 5 cm dead zone at rest,
# which says nothing about the loop), split in two halves. Stable iff the RMS tracking error
# over the window is below E_RMS_MAX_M and the RMS of the second half is at most GROWTH x
# that of the first + GROWTH_ABS_M. E_RMS_MAX_M = 0.15 m: the stable runs stay at 3-8 cm RMS
# (the dead zone is 3 cm while moving), the runaways are at metres, and the worst run of the
# paper's a_phi near the boundary (0.95 x Ti_crit) has 0.14 m; 0.15 m is 3-5 x the stable
# runs and well below the 0.25 m of the old loose check.
WINDOW_S, E_RMS_MAX_M, GROWTH, GROWTH_ABS_M = 10.0, 0.15, 2.0, 0.01
CRITERION = (f"observed stable = over the {WINDOW_S:g} s before the reference stops (T_travel, "
             f"while the robot moves) the RMS tracking error is below {E_RMS_MAX_M:g} m and the "
             f"RMS of the second {WINDOW_S / 2:g} s is at most {GROWTH:g} x that of the first "
             f"{WINDOW_S / 2:g} s + {100 * GROWTH_ABS_M:g} cm (bounded error, no growing "
             "oscillation). The rest phase after T_travel is not judged: there a stable run sits "
             "inside the 5 cm dead zone. Unstable runs do not oscillate for long: the error grows "
             "until both wheels saturate in the same direction, the robot loses its steering and "
             "drives away at 0.9 m/s, so the two classes are far apart (cm versus metres).")
# The heading gain of the secondary validation (`validation_clean_a_phi`), run only if the
# user's heading loop is linearly unstable (r a_phi / b >= 1): the one with r a_phi / b =
# CLEAN_GAIN_PER_STEP (a_phi = 1.0 with the paper's r, b), stable at every T_s with 8 dB gain
# margin, to separate the position loop from the heading instability. The damping-0.7 value
# (a_phi = 0.064 at T_s = 0.01 s) turns the robot so slowly that it never gets onto the path.
CLEAN_GAIN_PER_STEP = 0.4
NOISE_OFF = {"plant.sigma_xy": 0.0, "plant.sigma_phi": 0.0}

Simulate = Callable[[Any], Any]


class BadInput(ValueError):
    """A command-line value the analysis cannot use; str() is the one-line message."""


# ---- nonlinear runs --------------------------------------------------------------------------

def engine_simulate(engine: str, fmu_dir: Path | None = None) -> Simulate:
    """The simulator of a testbench engine (direct, fmpy, libcosim) with its own algorithm."""
    from ..loop.engines import ENGINES, NATIVE_ALGORITHM, RunOptions, run_system

    if engine not in ENGINES:
        raise BadInput(f"--engine {engine}: unknown (engines: {', '.join(ENGINES)})")
    opts = RunOptions(engine=engine, algorithm=NATIVE_ALGORITHM[engine],
                      **({} if fmu_dir is None else {"fmu_dir": fmu_dir}))
    if engine != "direct":  # the FMUs, built if missing or outdated
        from fmus.build import build_all

        build_all(opts.fmu_dir, verbose=False)
    return lambda system: run_system(system, opts)


def validation_scenario(ts: float, base: str = "I") -> Scenario:
    """Scenario I's path and start without obstacles (combiner weights 1: the TTC alone),
    t_end rounded to a whole number of steps."""
    sc = load_scenario(base)
    n = round(sc.t_end / ts)
    return dataclasses.replace(sc, ts=ts, t_end=n * ts, obstacles=())


def judge(t: np.ndarray, e: np.ndarray, t_stop: float) -> dict:
    """The 'observed stable' criterion (CRITERION) on an error time series; t_stop is the
    time the reference stops (the scenario's T_travel)."""
    first = (t >= t_stop - WINDOW_S - 1e-9) & (t < t_stop - WINDOW_S / 2 - 1e-9)
    second = (t >= t_stop - WINDOW_S / 2 - 1e-9) & (t < t_stop - 1e-9)
    finite = bool(np.all(np.isfinite(e))) and bool(first.any()) and bool(second.any())

    def rms(m: np.ndarray) -> float:
        return float(np.sqrt(np.mean(e[m] ** 2))) if finite else math.inf

    r1, r2, rw = rms(first), rms(second), rms(first | second)
    ok = finite and rw < E_RMS_MAX_M and r2 <= GROWTH * r1 + GROWTH_ABS_M
    return {"observed_stable": bool(ok), "rms_error_window_m": rw,
            "max_error_window_m": float(np.max(e[first | second])) if finite else math.inf,
            "rms_error_first_half_m": r1, "rms_error_second_half_m": r2,
            "rmse_m": float(np.sqrt(np.mean(e ** 2))) if finite else math.inf}


def _window_saturation(rec: Any, t_stop: float, w_max: float) -> float:
    t = np.asarray(rec.t)
    m = (t >= t_stop - WINDOW_S - 1e-9) & (t < t_stop - 1e-9)
    sat = (np.abs(rec["filter.wL_f"]) > w_max) | (np.abs(rec["filter.wD_f"]) > w_max)
    return float(np.mean(sat[m])) if m.any() else math.nan


def run_case(ti: float, ts: float, settings: dict, seed: int | None, simulate: Simulate,
             w_max: float = 15.0) -> tuple[dict, Any]:
    """One closed-loop run on the validation scenario; seed None = measurement noise off."""
    s = {**settings, "ttc.Ti": ti, "ttc.T_s": ts, **(NOISE_OFF if seed is None else {})}
    sc = validation_scenario(ts)
    system = build_system(sc, "pi", seed=seed, settings=s)
    from ..loop.engines import EngineError

    try:
        rec = simulate(system)
    except EngineError as exc:  # a run that stops (overflow, FMU error) is not stable
        if exc.partial is None:
            return {"observed_stable": False, "rms_error_window_m": math.inf,
                    "max_error_window_m": math.inf, "rmse_m": math.inf,
                    "saturated_window_fraction": math.nan, "error": str(exc)}, None
        rec = exc.partial
        res = judge(np.asarray(rec.t), tracking_error_m(rec), sc.T_travel)
        return res | {"observed_stable": False, "error": str(exc),
                      "saturated_window_fraction": math.nan}, rec
    res = judge(np.asarray(rec.t), tracking_error_m(rec), sc.T_travel)
    return res | {"saturated_window_fraction": _window_saturation(rec, sc.T_travel, w_max)}, rec


def saturation_and_heading(rec: Any, w_max: float) -> dict:
    """How the nonlinear loop really runs: wheel saturation and the heading wiggle (5-25 s)."""
    wl, wd = rec["filter.wL_f"], rec["filter.wD_f"]
    t = np.asarray(rec.t)
    moving = (t > 5.0) & (t < 25.0)
    dev = np.angle(np.exp(1j * (rec["plant.phi"] - rec["vv.phi_ref"])))[moving]
    s = np.sin(dev) - np.mean(np.sin(dev))
    f = np.fft.rfftfreq(len(s), float(t[1] - t[0]))
    power = np.abs(np.fft.rfft(s)) ** 2
    peaks = [i for i in range(1, len(power) - 1)
             if power[i] >= power[i - 1] and power[i] >= power[i + 1]]
    top = sorted(sorted(peaks, key=lambda i: -power[i])[:3], key=lambda i: f[i])
    return {
        "saturated_any_fraction": float(np.mean((np.abs(wl) > w_max) | (np.abs(wd) > w_max))),
        "saturated_both_fraction": float(np.mean((np.abs(wl) > w_max) & (np.abs(wd) > w_max))),
        "heading_within_30deg_fraction": float(np.mean(np.abs(dev) < math.radians(30.0))),
        "heading_backwards_fraction": float(np.mean(np.abs(dev) > math.pi / 2)),
        "heading_spectral_peaks_hz": [float(f[i]) for i in top],
    }


def model_check(p: sm.LoopParams, settings: dict, simulate: Simulate) -> dict:
    """The discrete model against the simulator where the linearisation is exact: a straight
    path, robot on it and aligned, no noise, no dead zone (d0 = 0), wheels unsaturated."""
    import control

    sc = dataclasses.replace(load_scenario("I"), ts=p.T_s, t_end=round(10.0 / p.T_s) * p.T_s,
                             obstacles=(), waypoints=((0.5, 3.0), (5.5, 3.0)),
                             start=(0.5, 3.0, 0.0), T_travel=20.0)
    s = {**settings, "ttc.Ti": p.Ti, "ttc.T_s": p.T_s, "ttc.d0": 0.0, **NOISE_OFF}
    rec = simulate(build_system(sc, "pi", settings=s))
    t = np.asarray(rec.t)
    resp = control.forced_response(sm.closed_loop_state_space(p), T=t,
                                   U=np.vstack([rec["vv.x_ref"], rec["vv.vx_ref"]]),
                                   X0=[sc.start[0], 0.0, 0.0])
    x_model = np.asarray(resp.outputs).ravel()
    w = max(float(np.max(np.abs(rec["filter.wL_f"]))), float(np.max(np.abs(rec["filter.wD_f"]))))
    return {"path": "straight line (0.5, 3) -> (5.5, 3) m in 20 s, 10 s simulated",
            "ti_s": p.Ti, "ts_s": p.T_s, "max_abs_diff_m": float(np.max(np.abs(
                x_model - rec["plant.x"]))), "max_lateral_m": float(np.max(np.abs(
                    rec["plant.y"] - 3.0))), "max_wheel_rad_s": w, "unsaturated": w < p.w_max}


# ---- analysis --------------------------------------------------------------------------------

def validation_tis(ti_crit: float | None, ti_paper: float) -> list[float]:
    ref = ti_crit if ti_crit else ti_paper
    return sorted({round(f * ref, 6) for f in TI_FACTORS} | {ti_paper})


def predicted_stable(p: sm.LoopParams, ti: float) -> bool:
    return sm.stability_measure(sm.position_loop_discrete(p.with_ti(ti))) < 0.0


def clean_a_phi(p: sm.LoopParams) -> float:
    """The heading gain of the secondary validation (see CLEAN_GAIN_PER_STEP)."""
    if p.heading_gain_per_step < 1.0:
        return p.a_phi
    return CLEAN_GAIN_PER_STEP * p.b / p.r


def validate_block(p: sm.LoopParams, settings: dict, simulate: Simulate,
                   seeds: Sequence[int], ts_validate: Sequence[float]) -> tuple[dict, dict]:
    """Nonlinear runs at p.a_phi: over Ti at p.T_s (noise off, and per seed), and over T_s at
    p.Ti; each with the prediction and whether it lies within 10 % of the critical Ti."""
    settings = {**settings, "ttc.a_phi": p.a_phi}
    crit_d = sm.ti_crit(p, sm.position_loop_discrete)
    out: dict[str, Any] = {"a_phi": p.a_phi, "heading_gain_per_step": p.heading_gain_per_step,
                           "heading_linearly_stable": p.heading_gain_per_step < 1.0,
                           "cross_track_loop": sm.cross_track_record(p),
                           "validation": [], "validation_noisy": [], "validation_ts": []}
    recs: dict[str, Any] = {}
    for ti in validation_tis(crit_d, p.Ti):
        pred = predicted_stable(p, ti)
        band = crit_d is not None and abs(ti / crit_d - 1.0) <= BAND
        res, rec = run_case(ti, p.T_s, settings, None, simulate, p.w_max)
        if rec is not None:
            recs[f"{ti:g}"] = rec
        out["validation"].append({"ti_s": ti, "a_phi": p.a_phi, "predicted_stable": pred,
                                  "observed_stable": res["observed_stable"],
                                  "within_10pct_of_crit": band, **res})
        if math.isclose(ti, p.Ti) and rec is not None:
            out["heading_observed"] = saturation_and_heading(rec, p.w_max)
        runs = [run_case(ti, p.T_s, settings, s, simulate, p.w_max)[0] for s in seeds]
        if runs:
            out["validation_noisy"].append({
                "ti_s": ti, "predicted_stable": pred, "within_10pct_of_crit": band,
                "seeds": list(seeds), "observed_stable": [r["observed_stable"] for r in runs],
                "rms_error_window_m": [r["rms_error_window_m"] for r in runs]})
    for ts in ts_validate:
        q = p.with_ts(ts)
        crit = sm.ti_crit(q, sm.position_loop_discrete)
        res = run_case(p.Ti, ts, settings, None, simulate, p.w_max)[0]
        noisy = [run_case(p.Ti, ts, settings, s, simulate, p.w_max)[0]["observed_stable"]
                 for s in seeds]
        out["validation_ts"].append({
            "ts_s": ts, "ti_s": p.Ti, "ti_crit_discrete_s": crit,
            "ti_over_crit": None if not crit else p.Ti / crit,
            "within_10pct_of_crit": crit is not None and crit > 0 and abs(
                p.Ti / crit - 1.0) <= BAND,
            "predicted_stable": predicted_stable(q, p.Ti),
            "observed_stable": res["observed_stable"], "observed_stable_noisy": noisy,
            "rms_error_window_m": res["rms_error_window_m"],
            "saturated_window_fraction": res["saturated_window_fraction"]})
    return out, recs


def disagreements(rows: list[dict]) -> list[dict]:
    """Rows outside the 10 % band where prediction and observation differ."""
    return [v for v in rows if not v["within_10pct_of_crit"]
            and v["predicted_stable"] != v["observed_stable"]]


def analyse(p: sm.LoopParams, tis: Sequence[float], ts_sweep: Sequence[float],
            settings: dict, *, validate: bool = True, seeds: Sequence[int] = SEEDS,
            ts_validate: Sequence[float] = TS_VALIDATE, simulate: Simulate | None = None,
            engine: str = "direct") -> tuple[dict, dict]:
    """Everything for stability.json, plus the recordings the plots need.

    Primary validation (`validation`, `validation_noisy`, `validation_ts`, heading gain
    `validation_a_phi`): the user's parameters exactly as given (the paper's a_phi = 9.335 by
    default). Secondary (`validation_clean_a_phi`, same inner structure as one block of
    `validate_block`): the same runs with the heading gain `clean_a_phi`, only if the given
    heading loop is linearly unstable (else None: it would repeat the primary)."""
    crit_c = sm.ti_crit(p, sm.position_loop_continuous)
    crit_d = sm.ti_crit(p, sm.position_loop_discrete)
    p_clean = dataclasses.replace(p, a_phi=clean_a_phi(p))
    data: dict[str, Any] = {
        "ts_s": p.T_s, "ti_paper_s": p.Ti,
        "ti_crit_continuous_s": crit_c,
        "ti_crit_continuous_closed_form_s": sm.ti_crit_routh(p),
        "ti_crit_discrete_s": crit_d,
        "ti_crit_zoh_s": sm.ti_crit(p, sm.position_loop_zoh),
        "ts_max_any_ti_s": sm.ts_max_proportional(p),
        "params": dataclasses.asdict(p) | {"K_per_s": p.K, "r_a_v": p.g},
        "margins": sm.sweep_ti(p, tis),
        "paper_ti": {"discrete": sm.loop_record(sm.position_loop_discrete(p)),
                     "zoh": sm.loop_record(sm.position_loop_zoh(p)),
                     "continuous": sm.loop_record(sm.position_loop_continuous(p))},
        "ts_sweep": sm.sweep_ts(p, ts_sweep),
        "heading_loop": sm.heading_analysis(p),
        "cross_track_loop": {"user_a_phi": sm.cross_track_record(p),
                             "clean_a_phi": sm.cross_track_record(p_clean),
                             "a_phi_scan": sm.cross_track_a_phi_scan(p)},
        "effective_gain": [
            {"fraction": k, "ti_crit_discrete_s": {
                f"{ts:g}": sm.ti_crit(dataclasses.replace(p, a_v=p.a_v * k).with_ts(ts),
                                      sm.position_loop_discrete)
                for ts in sorted({p.T_s, *ts_validate})}} for k in GAIN_FRACTIONS],
        "validation_engine": engine if validate else None,
        "validation_criterion": CRITERION,
        "validation_a_phi": p.a_phi,
        "validation": [], "validation_noisy": [], "validation_ts": [],
        "validation_clean_a_phi": None,
    }
    recs: dict[str, Any] = {}
    if not validate:
        return data, recs
    simulate = simulate or engine_simulate("direct")
    data["model_check"] = model_check(p, settings, simulate)
    user, recs = validate_block(p, settings, simulate, seeds, ts_validate)
    for key in ("validation", "validation_noisy", "validation_ts"):
        data[key] = user[key]
    if "heading_observed" in user:
        data["heading_loop"]["observed"] = user["heading_observed"]
    if not math.isclose(p_clean.a_phi, p.a_phi):
        data["validation_clean_a_phi"] = validate_block(p_clean, settings, simulate, seeds,
                                                        ts_validate)[0]
    return data, recs
