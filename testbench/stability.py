"""`python -m testbench.stability`: stability of the linearised PI loop against T_i and T_s.

Writes OUT/stability.json, OUT/report.md and PNG plots. The linear models are in
`stability_model.py`, the plots and the report text in `stability_report.py`; this module
runs the nonlinear closed loop (direct simulator, or another engine of testbench.run) to
check the prediction. Exit status: 0 done, 2 bad input.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import stability_model as sm
from .metrics import tracking_error_m
from .scenario import Scenario, ScenarioError, load_scenario
from .system import SettingError, build_system, check_settings, parse_settings

# Validation: Ti at these multiples of the predicted critical value (both sides), plus the
# paper's Ti; the 10 % band around the critical value is where disagreement is allowed.
TI_FACTORS = (0.4, 0.6, 0.8, 0.95, 1.05, 1.2, 1.5, 2.0, 4.0)
BAND = 0.10
TS_SWEEP = (0.001, 0.002, 0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.035, 0.04, 0.045, 0.05)
TS_VALIDATE = (0.005, 0.01, 0.02, 0.03, 0.04, 0.05)
GAIN_FRACTIONS = (1.0, 0.8, 0.6, 0.5)
SEEDS = (1, 2, 3)
# "Observed stable": over the last WINDOW seconds the error stays below E_MAX and its RMS
# is not more than GROWTH times that of the WINDOW seconds before (+ 1 cm for noise).
WINDOW_S, E_MAX_M, GROWTH, GROWTH_ABS_M = 5.0, 0.5, 2.0, 0.01
CRITERION = (f"observed stable = over the last {WINDOW_S:g} s the tracking error stays below "
             f"{E_MAX_M:g} m and its RMS is at most {GROWTH:g} x the RMS of the {WINDOW_S:g} s "
             f"before + {100 * GROWTH_ABS_M:g} cm (bounded error, no growing oscillation). "
             "Unstable runs do not oscillate for long: the error grows until both wheels "
             "saturate in the same direction, the robot loses its steering and drives away at "
             "0.9 m/s, so the two classes are far apart (cm versus tens of m).")
NOISE_OFF = {"plant.sigma_xy": 0.0, "plant.sigma_phi": 0.0}

Simulate = Callable[[Any], Any]


class BadInput(ValueError):
    """A command-line value the analysis cannot use; str() is the one-line message."""


# ---- nonlinear runs --------------------------------------------------------------------------

def engine_simulate(engine: str, fmu_dir: Path | None = None) -> Simulate:
    """The simulator of a testbench engine (direct, fmpy, libcosim) with its own algorithm."""
    from .engines import ENGINES, NATIVE_ALGORITHM, RunOptions, run_system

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


def judge(t: np.ndarray, e: np.ndarray) -> dict:
    """The 'observed stable' criterion (CRITERION) on an error time series."""
    last = t >= t[-1] - WINDOW_S - 1e-9
    prev = (t >= t[-1] - 2 * WINDOW_S - 1e-9) & ~last
    finite = bool(np.all(np.isfinite(e)))
    rms_last = float(np.sqrt(np.mean(e[last] ** 2))) if finite else math.inf
    rms_prev = float(np.sqrt(np.mean(e[prev] ** 2))) if finite and prev.any() else math.inf
    max_last = float(np.max(e[last])) if finite else math.inf
    ok = finite and max_last < E_MAX_M and rms_last <= GROWTH * rms_prev + GROWTH_ABS_M
    rmse = float(np.sqrt(np.mean(e ** 2))) if finite else math.inf
    return {"observed_stable": bool(ok), "max_error_last_m": max_last, "rmse_m": rmse,
            "rms_error_last_m": rms_last, "rms_error_prev_m": rms_prev}


def run_case(ti: float, ts: float, settings: dict, seed: int | None, simulate: Simulate
             ) -> tuple[dict, Any]:
    """One closed-loop run on the validation scenario; seed None = measurement noise off."""
    s = {**settings, "ttc.Ti": ti, "ttc.T_s": ts, **(NOISE_OFF if seed is None else {})}
    system = build_system(validation_scenario(ts), "pi", seed=seed, settings=s)
    from .engines import EngineError

    try:
        rec = simulate(system)
    except EngineError as exc:  # a run that stops (overflow, FMU error) is not stable
        if exc.partial is None:
            return {"observed_stable": False, "max_error_last_m": math.inf, "rmse_m": math.inf,
                    "rms_error_last_m": math.inf, "rms_error_prev_m": math.inf,
                    "error": str(exc)}, None
        rec = exc.partial
        res = judge(np.asarray(rec.t), tracking_error_m(rec))
        return res | {"observed_stable": False, "error": str(exc)}, rec
    return judge(np.asarray(rec.t), tracking_error_m(rec)), rec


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


def analyse(p: sm.LoopParams, tis: Sequence[float], ts_sweep: Sequence[float],
            settings: dict, *, validate: bool = True, seeds: Sequence[int] = SEEDS,
            ts_validate: Sequence[float] = TS_VALIDATE, simulate: Simulate | None = None
            ) -> tuple[dict, dict]:
    """Everything for stability.json, plus the recordings the plots need."""
    crit_c = sm.ti_crit(p, sm.position_loop_continuous)
    crit_d = sm.ti_crit(p, sm.position_loop_discrete)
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
        "effective_gain": [
            {"fraction": k, "ti_crit_discrete_s": {
                f"{ts:g}": sm.ti_crit(dataclasses.replace(p, a_v=p.a_v * k).with_ts(ts),
                                      sm.position_loop_discrete)
                for ts in sorted({p.T_s, *ts_validate})}} for k in GAIN_FRACTIONS],
        "validation_criterion": CRITERION,
        "validation": [], "validation_noisy": [], "validation_ts": [],
    }
    recs: dict[str, Any] = {}
    if not validate:
        return data, recs
    simulate = simulate or engine_simulate("direct")
    data["model_check"] = model_check(p, settings, simulate)
    for ti in validation_tis(crit_d, p.Ti):
        pred = predicted_stable(p, ti)
        band = crit_d is not None and abs(ti / crit_d - 1.0) <= BAND
        res, rec = run_case(ti, p.T_s, settings, None, simulate)
        if rec is not None:
            recs[f"{ti:g}"] = rec
        data["validation"].append({"ti_s": ti, "predicted_stable": pred,
                                   "observed_stable": res["observed_stable"],
                                   "within_10pct_of_crit": band, **res})
        if math.isclose(ti, p.Ti) and rec is not None:
            data["heading_loop"]["observed"] = saturation_and_heading(rec, p.w_max)
        runs = [run_case(ti, p.T_s, settings, s, simulate)[0] for s in seeds]
        if runs:
            data["validation_noisy"].append({
                "ti_s": ti, "predicted_stable": pred, "within_10pct_of_crit": band,
                "seeds": list(seeds), "observed_stable": [r["observed_stable"] for r in runs],
                "max_error_last_m": [r["max_error_last_m"] for r in runs]})
    for ts in ts_validate:
        q = p.with_ts(ts)
        crit = sm.ti_crit(q, sm.position_loop_discrete)
        res = run_case(p.Ti, ts, settings, None, simulate)[0]
        noisy = [run_case(p.Ti, ts, settings, s, simulate)[0]["observed_stable"] for s in seeds]
        data["validation_ts"].append({
            "ts_s": ts, "ti_s": p.Ti, "ti_crit_discrete_s": crit,
            "predicted_stable": predicted_stable(q, p.Ti),
            "observed_stable": res["observed_stable"], "observed_stable_noisy": noisy,
            "max_error_last_m": res["max_error_last_m"]})
    return data, recs


# ---- command line ----------------------------------------------------------------------------

def _positive(name: str, values: Sequence[float]) -> list[float]:
    for v in values:
        if not (math.isfinite(v) and v > 0.0):
            raise BadInput(f"{name} {v:g}: must be a positive number of seconds")
    return [float(v) for v in values]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m testbench.stability",
                                description=__doc__.split("\n")[0])
    p.add_argument("--ti", type=float, nargs="+", default=None, metavar="S",
                   help="T_i values of the sweep (default: 25 values from 0.05 to 5 s and "
                        "the paper's)")
    p.add_argument("--ts", type=float, default=None, metavar="S",
                   help="sampling time T_s of the discrete analysis and the runs "
                        "(default: the scenario's, 0.01 s)")
    p.add_argument("--ts-sweep", type=float, nargs="+", default=list(TS_SWEEP), metavar="S",
                   help="T_s values of the T_s sweep")
    p.add_argument("--validate-ts", type=float, nargs="*", default=list(TS_VALIDATE),
                   metavar="S", help="T_s values of the nonlinear runs at the paper's T_i")
    p.add_argument("--seeds", type=int, nargs="*", default=list(SEEDS), metavar="N",
                   help="noise seeds of the runs with measurement noise (none: skip them)")
    p.add_argument("--no-validation", action="store_true",
                   help="linear analysis only, no closed-loop runs")
    p.add_argument("--set", dest="settings", action="append", default=[],
                   metavar="BLOCK.PARAM=VALUE", help="override a block parameter (repeatable)")
    p.add_argument("--engine", default="fmpy",
                   help="engine of the validation runs: fmpy (the FMUs, default), direct "
                        "or libcosim")
    p.add_argument("--fmu-dir", type=Path, default=None,
                   help="FMUs for the fmpy/libcosim engines (default: build/fmus)")
    p.add_argument("--out", type=Path, default=Path("results/stability"))
    return p


def _prepare(args: argparse.Namespace) -> tuple[sm.LoopParams, list[float], dict]:
    settings = parse_settings(args.settings)
    check_settings(settings, ["pi"])
    if args.ts is not None:
        _positive("--ts", [args.ts])
        settings["ttc.T_s"] = args.ts
    _positive("--ts-sweep", args.ts_sweep)
    _positive("--validate-ts", args.validate_ts)
    if any(s < 0 for s in args.seeds):
        raise BadInput("--seeds: must be integers >= 0")
    sc = load_scenario("I")
    ts = float(settings.get("ttc.T_s", sc.ts))
    settings["ttc.T_s"] = ts
    system = build_system(dataclasses.replace(sc, ts=ts, t_end=round(sc.t_end / ts) * ts),
                          "pi", settings=settings)
    p = sm.params_from_system(system)
    if args.ti is not None:
        tis = _positive("--ti", args.ti)
    else:
        tis = sorted({*np.geomspace(0.05, 5.0, 25).round(6).tolist(), p.Ti})
    return p, tis, settings


def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, np.generic):
        return _json_safe(x.item())
    return x


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        p, tis, settings = _prepare(args)
        simulate = None if args.no_validation else engine_simulate(args.engine, args.fmu_dir)
    except (BadInput, SettingError, ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    data, recs = analyse(p, tis, args.ts_sweep, settings, validate=not args.no_validation,
                         seeds=args.seeds, ts_validate=args.validate_ts, simulate=simulate)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    from .stability_report import write_figures, write_report

    figures = write_figures(p, data, recs, out)
    data["figures"] = figures
    (out / "stability.json").write_text(json.dumps(_json_safe(data), indent=1, allow_nan=False))
    write_report(data, figures, out / "report.md")
    crit_d = data["ti_crit_discrete_s"]
    print(f"Ti_crit continuous {data['ti_crit_continuous_s']:.4f} s, discrete at T_s = "
          f"{p.T_s:g} s: {'none' if crit_d is None else f'{crit_d:.4f} s'}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
