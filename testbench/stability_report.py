"""Plots (matplotlib, Agg) and the Markdown report of `python -m testbench.stability`."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from . import stability_model as sm


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _freq(loop: Any, w: np.ndarray) -> np.ndarray:
    import control

    r = control.frequency_response(loop, w)
    return np.asarray(r.magnitude).ravel() * np.exp(1j * np.asarray(r.phase).ravel())


def write_figures(p: sm.LoopParams, data: dict, recs: dict, out: Path) -> dict[str, str]:
    """Bode + Nyquist at the paper's Ti, pole map and margins over Ti, Ti_crit over T_s,
    error of the validation runs. Returns {name: file name}; every figure is closed."""
    plt = _plt()
    figs: dict[str, str] = {}

    # Bode and Nyquist of the position loop at the paper's Ti.
    loops = {"continuous L(s)": sm.position_loop_continuous(p),
             f"discrete L(z), T_s = {p.T_s:g} s": sm.position_loop_discrete(p),
             "textbook ZOH": sm.position_loop_zoh(p)}
    w = np.geomspace(0.1, math.pi / p.T_s * 0.999, 800)
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5), layout="constrained")
    for label, loop in loops.items():
        h = _freq(loop, w)
        ax[0].semilogx(w, 20 * np.log10(np.abs(h)), label=label)
        ax[1].semilogx(w, np.degrees(np.unwrap(np.angle(h))), label=label)
        ax[2].plot(h.real, h.imag, label=label)
        ax[2].plot(h.real, -h.imag, color=ax[2].lines[-1].get_color(), ls=":")
    ax[0].axhline(0, color="k", lw=0.5)
    ax[1].axhline(-180, color="k", lw=0.5)
    ax[2].plot([-1], [0], "r+", ms=12)
    ax[2].set(xlim=(-3, 1), ylim=(-2, 2), xlabel="Re", ylabel="Im",
              title="Nyquist (zoom around -1)")
    ax[0].set(xlabel="rad/s", ylabel="|L| dB", title=f"Bode, Ti = {p.Ti:g} s")
    ax[1].set(xlabel="rad/s", ylabel="phase deg")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].legend(fontsize=8)
    figs["bode_nyquist"] = _save(plt, fig, out, "bode_nyquist.png")

    # Pole map over Ti.
    rows = data["margins"]
    tis = np.array([r["ti_s"] for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    c = np.log10(tis)
    for r, ci in zip(rows, c):
        z = np.array([complex(*q) for q in r["poles_z"]])
        s = np.array([complex(*q) for q in r["continuous"]["poles_s"]])
        ax[0].scatter(z.real, z.imag, c=[ci] * len(z), vmin=c.min(), vmax=c.max(), s=10,
                      cmap="viridis")
        sc = ax[1].scatter(s.real, s.imag, c=[ci] * len(s), vmin=c.min(), vmax=c.max(), s=10,
                           cmap="viridis")
    th = np.linspace(0, 2 * np.pi, 400)
    ax[0].plot(np.cos(th), np.sin(th), "k", lw=0.5)
    ax[0].set(xlim=(0.9, 1.02), ylim=(-0.12, 0.12), aspect="equal", xlabel="Re z",
              ylabel="Im z", title=f"closed-loop poles, z-plane, T_s = {p.T_s:g} s")
    ax[1].axvline(0, color="k", lw=0.5)
    ax[1].set(xlabel="Re s", ylabel="Im s", title="closed-loop poles, s-plane")
    fig.colorbar(sc, ax=ax, label="log10 Ti [s]")
    figs["pole_map"] = _save(plt, fig, out, "pole_map.png")

    # Margins versus Ti.
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5), layout="constrained")
    gm = [np.nan if r["gain_margin_db"] is None else r["gain_margin_db"] for r in rows]
    ax[0].semilogx(tis, gm, "o-", ms=3, label="discrete")
    ax[1].semilogx(tis, [_nan(r["phase_margin_deg"]) for r in rows], "o-", ms=3,
                   label="discrete")
    ax[1].semilogx(tis, [_nan(r["continuous"]["phase_margin_deg"]) for r in rows], "s-", ms=3,
                   label="continuous")
    for a, lab in zip(ax, ("gain margin dB (continuous: infinite)", "phase margin deg")):
        a.axhline(0, color="k", lw=0.5)
        for key, ls in (("ti_crit_continuous_s", ":"), ("ti_crit_discrete_s", "--")):
            if data[key]:
                a.axvline(data[key], color="r", ls=ls, lw=1, label=key)
        a.set(xlabel="Ti [s]", ylabel=lab)
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    figs["margins_vs_ti"] = _save(plt, fig, out, "margins_vs_ti.png")

    # Critical Ti versus T_s.
    ts_rows = data["ts_sweep"]
    fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    ts = [r["ts_s"] for r in ts_rows]
    ax.semilogy(ts, [_nan(r["ti_crit_discrete_s"]) for r in ts_rows], "o-",
                label="implementation (filter output held)")
    ax.semilogy(ts, [_nan(r["ti_crit_zoh_s"]) for r in ts_rows], "s-", label="textbook ZOH")
    ax.axhline(p.tau, color="k", ls=":", label="continuous (= tau)")
    ax.axvline(data["ts_max_any_ti_s"], color="r", ls="--", label="T_s = 1/(r a_v Kp)")
    ax.axhline(p.Ti, color="g", lw=0.8, label=f"paper's Ti = {p.Ti:g} s")
    ax.set(xlabel="T_s [s]", ylabel="critical Ti [s]", title="stable above the curve")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    figs["ti_crit_vs_ts"] = _save(plt, fig, out, "ti_crit_vs_ts.png")

    if recs:
        fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
        for key, rec in recs.items():
            e = np.hypot(rec["vv.x_ref"] - rec["plant.x"], rec["vv.y_ref"] - rec["plant.y"])
            ax.semilogy(rec.t, np.maximum(e, 1e-4), lw=0.8, label=f"Ti = {key} s")
        ax.set(xlabel="t [s]", ylabel="tracking error [m]",
               title=f"validation runs, no noise, T_s = {p.T_s:g} s")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        figs["validation"] = _save(plt, fig, out, "validation.png")
    return figs


def _nan(x: float | None) -> float:
    return math.nan if x is None else x


def _save(plt: Any, fig: Any, out: Path, name: str) -> str:
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _f(x: float | None, fmt: str = ".3f", none: str = "-") -> str:
    return none if x is None or (isinstance(x, float) and not math.isfinite(x)) else \
        format(x, fmt)


def _yn(b: bool) -> str:
    return "stable" if b else "unstable"


def write_report(data: dict, figs: dict[str, str], path: Path) -> None:
    path.write_text(report_text(data, figs))


def report_text(data: dict, figs: dict[str, str]) -> str:
    """The report as Markdown; every number comes from `data` (stability.json)."""
    p = data["params"]
    ts, ti = data["ts_s"], data["ti_paper_s"]
    cd, cc, cz = data["ti_crit_discrete_s"], data["ti_crit_continuous_s"], data["ti_crit_zoh_s"]
    h = data["heading_loop"]
    pd = data["paper_ti"]["discrete"]
    L: list[str] = []
    add = L.append
    add("# Stability of the linearised PI tracking loop (eq. 2-4) against T_i and T_s\n")
    add("Generated by `python -m testbench.stability`; numbers are in `stability.json`.\n")
    add("## Summary\n")
    add(f"- Parameters: Kp = {p['Kp']:g} 1/s, Ti = {ti:g} s, a_v = {p['a_v']:g}, "
        f"a_phi = {p['a_phi']:g}, G_F = 1/({p['tau']:g} s + 1), r = {p['r']:g} m, "
        f"b = {p['b']:g} m, T_s = {ts:g} s. Loop gain K = r a_v Kp = {p['K_per_s']:.3f} 1/s.")
    add(f"- **Position loop, continuous:** stable iff Ti > tau = {cc:.4f} s (Routh-Hurwitz, "
        "independent of Kp, a_v, r).")
    add(f"- **Position loop, sampled at T_s = {ts:g} s (as implemented):** stable iff "
        f"Ti > {_f(cd, '.4f', 'no Ti')} s. At the paper's Ti = {ti:g} s: "
        f"{_yn(pd['stable'])}, max pole radius {pd['max_pole_radius']:.4f}, gain margin "
        f"{_f(pd['gain_margin_db'], '.1f')} dB, phase margin {_f(pd['phase_margin_deg'], '.1f')}"
        " deg: stable but thin.")
    add(f"- **No Ti stabilises the position loop for T_s >= 1/(r a_v Kp) = "
        f"{data['ts_max_any_ti_s'] * 1000:.1f} ms**; the critical Ti rises steeply before that.")
    add(f"- **Heading loop (eq. 3-4):** the correction per step is r a_phi / b = "
        f"{h['gain_per_step']:.3f}. Sampled, the loop is linearly stable iff r a_phi / b < 1, "
        f"i.e. a_phi < b/r = {h['a_phi_max_discrete']:g}, for every T_s: with the paper's "
        f"a_phi = {p['a_phi']:g} it is **linearly unstable at every T_s**. Continuous it is "
        f"stable but with damping {h['continuous']['damping']:.3f}. In the nonlinear loop the "
        "+-15 rad/s saturation turns the instability into a bounded limit cycle (below).")
    ok = [v for v in data["validation"] if not v["within_10pct_of_crit"]]
    agree = sum(v["predicted_stable"] == v["observed_stable"] for v in ok)
    if data["validation"]:
        add(f"- **Validation** (nonlinear closed loop, no noise): prediction and observation "
            f"agree for {agree} of {len(ok)} Ti values further than 10 % from the critical "
            "value. With measurement noise the boundary becomes a band (section 6).")
    add("")

    add("## 1. Loop and assumptions\n")
    add("Signal chain per step T_s (testbench/system.py): TTC (eq. 2-4, outputs at t_k from "
        "inputs at t_k, no computational delay) -> combiner (weights 1/0 far from obstacles) "
        "-> output filter G_F (exact discretisation for a held input, outputs its state) -> "
        "saturation +-15 rad/s -> diff drive (eq. 1, exact arc over the step, outputs its "
        "state).\n")
    add("Linearisation of the position loop along the path:\n")
    add("1. Far from obstacles (combiner weights 1/0) and |e_z| >> d: the dead-zone factor "
        "(|e_z| - d)/|e_z| of eq. 2 is 1. (d = d0 - min(d0, |v*|/k) is at most 5 cm and "
        "only 1-2 cm while moving; the factor only lowers the gain.)")
    add("2. The heading follows phi_z, so the robot moves along v_z, and v_z points forward "
        "(|v_z| = the along-path component).")
    add(f"3. No saturation: both wheels get a_v |v_z| through G_F, so the robot speed is "
        f"r (w_L + w_D)/2 = r a_v |v_z| filtered: **the gain r a_v = {p['r_a_v']:.4f}**. "
        "Note r a_v = 4, not 1: the feedforward v* alone would drive the robot 4 x too fast; "
        "the integral carries the steady state Kp e_zi/Ti = -(1 - 1/(r a_v)) v*.")
    add("4. The integral of eq. 2 closes the loop on the position error e = x* - x.\n")
    add("Continuous: L(s) = Kp (1 + 1/(Ti s)) r a_v / (tau s + 1) / s. Characteristic "
        "polynomial tau Ti s^3 + Ti s^2 + K Ti s + K (K = r a_v Kp). Routh-Hurwitz: all "
        "coefficients positive and Ti * K Ti > tau Ti * K, i.e. **Ti_crit = tau**; at Ti = "
        "tau the poles sit at s = +-j sqrt(K/tau) "
        f"= +-j{math.sqrt(p['K_per_s'] / p['tau']):.2f} rad/s. The closed form does not "
        "depend on K: a stiffer Kp never destabilises the continuous loop.\n")
    add("Discrete, exactly as implemented: C(z) = Kp (1 + T_s/(Ti (z - 1))) (rectangle-rule "
        "integral updated after the output), F(z) = (1 - a)/(z - a) with a = e^(-T_s/tau) "
        "(filter output = state, from inputs up to t_{k-1}), P(z) = r a_v T_s/(z - 1) (the "
        "plant integrates the filter output held over the step). Characteristic polynomial\n")
    add("    Ti (z - 1)^2 (z - a) + K T_s (1 - a) (Ti (z - 1) + T_s) = 0.\n")
    add("Because the filter's output is held in front of the plant, F(z) P(z) has relative "
        "degree 2: about half a step more lag than the textbook ZOH sampling of "
        "r a_v / (s (tau s + 1)), which is listed for comparison ('textbook ZOH'). For "
        "Ti -> infinity (P only) the Jury test gives the closed form **K T_s < 1**.")
    mc = data.get("model_check")
    if mc:
        add(f"\nModel check: on a straight path, robot on it and aligned, no noise, d0 = 0 "
            f"(assumptions 1-3 hold exactly, max wheel speed {mc['max_wheel_rad_s']:.1f} "
            f"rad/s), the direct simulator and the closed-loop state-space model "
            f"(`closed_loop_state_space`, written from the block equations) differ by at most "
            f"**{mc['max_abs_diff_m']:.1e} m** over {mc['path'].split(', ')[-1]}.")
    add("")

    add(f"## 2. Sweep over T_i at T_s = {ts:g} s\n")
    add(f"Critical Ti by bisection (relative tolerance 1e-10): continuous {cc:.5f} s "
        f"(closed form {data['ti_crit_continuous_closed_form_s']:.5f} s), discrete as "
        f"implemented {_f(cd, '.5f', 'none')} s, textbook ZOH {_f(cz, '.5f', 'none')} s.\n")
    add("| Ti [s] | stable | max pole radius | GM [dB] | PM [deg] | continuous: stable | "
        "PM [deg] |")
    add("|---:|:---:|---:|---:|---:|:---:|---:|")
    for r in data["margins"]:
        c = r["continuous"]
        add(f"| {r['ti_s']:.4g} | {_yn(r['stable'])} | {r['max_pole_radius']:.5f} | "
            f"{_f(r['gain_margin_db'], '.2f')} | {_f(r['phase_margin_deg'], '.2f')} | "
            f"{_yn(c['stable'])} | {_f(c['phase_margin_deg'], '.2f')} |")
    add("\nThe continuous loop has an infinite gain margin (the phase never reaches -180 deg "
        "at a finite frequency). Gain margins of unstable rows are those of the Bode "
        "crossing, shown for continuity.\n")
    for key, cap in (("bode_nyquist", "Bode and Nyquist at the paper's Ti"),
                     ("pole_map", "closed-loop poles over Ti"),
                     ("margins_vs_ti", "margins versus Ti")):
        if key in figs:
            add(f"![{cap}]({figs[key]})\n")

    add(f"## 3. Sweep over T_s (Ti = {ti:g} s)\n")
    add("| T_s [s] | Ti_crit implemented [s] | Ti_crit textbook ZOH [s] | stable at Ti | "
        "max pole radius | GM [dB] | PM [deg] |")
    add("|---:|---:|---:|:---:|---:|---:|---:|")
    for r in data["ts_sweep"]:
        add(f"| {r['ts_s']:g} | {_f(r['ti_crit_discrete_s'], '.4f', 'none')} | "
            f"{_f(r['ti_crit_zoh_s'], '.4f', 'none')} | {_yn(r['stable'])} | "
            f"{r['max_pole_radius']:.4f} | {_f(r['gain_margin_db'], '.2f')} | "
            f"{_f(r['phase_margin_deg'], '.2f')} |")
    add(f"\n'none': no Ti stabilises the loop (T_s >= 1/K = {data['ts_max_any_ti_s']:.4f} s)."
        "\n")
    if "ti_crit_vs_ts" in figs:
        add(f"![critical Ti versus T_s]({figs['ti_crit_vs_ts']})\n")

    add("## 4. Heading loop\n")
    hc, hd = h["continuous"], h["discrete"]
    add(f"phi_dot = (r/b) a_phi (phi_z - phi)/T_s through G_F: L_h(s) = K_h/(s (tau s + 1)), "
        f"K_h = r a_phi/(b T_s) = {hc['K_h_per_s']:.1f} 1/s at T_s = {ts:g} s. Continuous: "
        f"always stable, but w_n = {hc['wn_rad_s']:.1f} rad/s and damping "
        f"{hc['damping']:.3f} (phase margin {_f(hc['phase_margin_deg'], '.1f')} deg), and "
        "K_h grows as 1/T_s.\n")
    add("Sampled (same chain as the position loop): L_h(z) = (r a_phi/b)(1 - a)/((z - 1)"
        "(z - a)), characteristic z^2 - (1 + a) z + a + (r a_phi/b)(1 - a). Jury: the product "
        "of the roots a + (r a_phi/b)(1 - a) must stay below 1, i.e. **r a_phi / b < 1** "
        "whatever T_s and tau are: the a_phi/T_s gain of eq. 4 makes the correction per step "
        "independent of T_s, so a smaller T_s does not help. "
        f"Here r a_phi / b = {h['gain_per_step']:.3f}: poles at radius "
        f"{hd['max_pole_radius']:.4f} ({_yn(hd['stable'])}), oscillating at "
        f"{hd['oscillation_rad_s']:.1f} rad/s and growing by e^({hd['growth_per_s']:.2f} t); "
        f"gain margin {_f(hd['gain_margin_db'], '.1f')} dB at the -180 deg crossing "
        f"{_f(hd['w_phase_crossover_rad_s'], '.1f')} rad/s (period "
        f"{2 * math.pi / hd['w_phase_crossover_rad_s']:.3f} s).\n")
    obs = h.get("observed")
    if obs:
        paper = [v for v in data["validation"] if math.isclose(v["ti_s"], ti)]
        rmse = f" (RMS {100 * paper[0]['rmse_m']:.1f} cm over the run)" if paper else ""
        peaks = ", ".join(f"{x:.2f}" for x in obs["heading_spectral_peaks_hz"])
        add(f"What the saturation does (nonlinear loop, Ti = {ti:g} s, no noise, 5-25 s): the "
            "heading oscillation grows until the filtered wheel commands pass +-15 rad/s and "
            f"then stays bounded. At least one wheel is saturated "
            f"{100 * obs['saturated_any_fraction']:.0f} % of the steps, both "
            f"{100 * obs['saturated_both_fraction']:.0f} %. The heading is within 30 deg of the "
            f"path {100 * obs['heading_within_30deg_fraction']:.0f} % of the time and faces "
            f"backwards {100 * obs['heading_backwards_fraction']:.0f} % (the robot overshoots "
            "the reference, v_z flips and it turns on the spot). It is not a clean limit "
            f"cycle: the spectrum of sin(phi - phi*) has its largest peaks at {peaks} Hz "
            f"(describing-function estimate for a memoryless saturation: the -180 deg crossing, "
            f"{hd['w_phase_crossover_rad_s'] / (2 * math.pi):.2f} Hz). The tracking error stays "
            f"bounded{rmse}. The saturation is what keeps this loop bounded: the linear "
            "analysis says plainly that a_phi is too large for any T_s.\n")

    add("## 5. Why the nonlinear loop tolerates smaller Ti than predicted\n")
    add("With the wheels saturated most of the time, a change of a_v |v_z| reaches the "
        "robot speed only through the unsaturated wheel (or not at all): the effective speed "
        "gain is below r a_v. Ti_crit of the implemented discrete loop if the gain were a "
        "fraction of r a_v:\n")
    tss = list(data["effective_gain"][0]["ti_crit_discrete_s"])
    add("| gain fraction | " + " | ".join(f"T_s = {t} s" for t in tss) + " |")
    add("|---:|" + "---:|" * len(tss))
    for r in data["effective_gain"]:
        add(f"| {r['fraction']:g} | " + " | ".join(
            _f(r["ti_crit_discrete_s"][t], ".3f", "none") for t in tss) + " |")
    lo, hi = _observed_bracket(data["validation"])
    if lo is not None and hi is not None:
        fits = [f"{q['fraction']:g}" for q in data["effective_gain"]
                if (c := q["ti_crit_discrete_s"].get(f"{ts:g}")) is not None and lo <= c <= hi]
        add(f"\nWithout noise the nonlinear loop at T_s = {ts:g} s turns unstable between Ti = "
            f"{lo:.3g} and {hi:.3g} s (section 6); gain fractions whose Ti_crit falls in that "
            f"bracket: {', '.join(fits) or 'none of the listed'}. The linear prediction with the "
            "full gain errs on the safe side near T_s = 0.01 s; at larger T_s the discrepancy "
            "grows (section 6, T_s table).\n")

    add("## 6. Validation against the nonlinear closed loop\n")
    add("Runs: Scenario I's path and start, obstacles removed (the combiner passes the TTC "
        "through, the loop analysed), the full nonlinear blocks (dead zone, |v_z|, wrap, "
        f"saturation, arc kinematics), direct simulator, T_s = {ts:g} s. Criterion: "
        f"{data['validation_criterion']}\n")
    if data["validation"]:
        add("Primary table, measurement noise off (the linear model has no noise):\n")
        add("| Ti [s] | Ti / Ti_crit | predicted | observed | max error last 5 s [m] | "
            "agree |")
        add("|---:|---:|:---:|:---:|---:|:---:|")
        for v in data["validation"]:
            ratio = v["ti_s"] / cd if cd else math.nan
            agree = "yes" if v["predicted_stable"] == v["observed_stable"] else (
                "no (within 10 %)" if v["within_10pct_of_crit"] else "**no**")
            add(f"| {v['ti_s']:.4g} | {ratio:.2f} | {_yn(v['predicted_stable'])} | "
                f"{_yn(v['observed_stable'])} | {v['max_error_last_m']:.3g} | {agree} |")
        add("")
    if data["validation_noisy"]:
        seeds = data["validation_noisy"][0]["seeds"]
        add(f"With the paper's measurement noise (1 cm, 1 deg), seeds {seeds}: observed "
            "stable per seed.\n")
        add("| Ti [s] | Ti / Ti_crit | predicted | observed (per seed) |")
        add("|---:|---:|:---:|:---|")
        for v in data["validation_noisy"]:
            ratio = v["ti_s"] / cd if cd else math.nan
            add(f"| {v['ti_s']:.4g} | {ratio:.2f} | {_yn(v['predicted_stable'])} | "
                + ", ".join("S" if s else "U" for s in v["observed_stable"]) + " |")
        add("\nNear the critical value the outcome with noise depends on the noise "
            "realisation: the runaway (both wheels saturated forward, steering lost) is an "
            "attractor that a disturbance can trigger or avoid. Treat 0.8-1.2 x Ti_crit as "
            "a band of chance, not a line.\n")
    if data["validation_ts"]:
        add(f"Over T_s at Ti = {ti:g} s (noise off; noisy seeds in brackets):\n")
        add("| T_s [s] | Ti_crit [s] | predicted | observed | with noise |")
        add("|---:|---:|:---:|:---:|:---|")
        for v in data["validation_ts"]:
            add(f"| {v['ts_s']:g} | {_f(v['ti_crit_discrete_s'], '.3f', 'none')} | "
                f"{_yn(v['predicted_stable'])} | {_yn(v['observed_stable'])} | "
                + ", ".join("S" if s else "U" for s in v["observed_stable_noisy"]) + " |")
        add("\nWhere the linear model predicts instability at this Ti (larger T_s) the "
            "nonlinear runs are erratic: some survive, some run away, depending on the noise "
            "realisation and on the saturated heading wiggle (section 5). None of these T_s "
            "gives dependable stability; the predicted-stable ones all survived.\n")
    if "validation" in figs:
        add(f"![validation runs]({figs['validation']})\n")

    add("## 7. What it means for choosing T_i and T_s\n")
    add(f"- Keep **Ti well above tau = {p['tau']:g} s** and above the sampled critical value "
        f"({_f(cd, '.3f', 'none')} s at T_s = {ts:g} s). The paper's warning that a smaller "
        "Ti 'may lead to instability' is this boundary: below it the along-path error "
        "oscillates with growing amplitude, the integral winds up, both wheels saturate "
        "forward and the robot drives off.")
    add(f"- The paper's Ti = {ti:g} s is stable at T_s = {ts:g} s with a thin phase margin "
        f"({_f(pd['phase_margin_deg'], '.1f')} deg). For a phase margin of 15 deg or more "
        f"choose Ti >= {_f(_ti_for_pm(data, 15.0), '.2g', '?')} s (section 2)." + _rmse_note(data))
    add(f"- **T_s must stay well below 1/(r a_v Kp) = {data['ts_max_any_ti_s'] * 1000:.1f} ms**;"
        f" at T_s = 0.02 s Ti_crit is already "
        f"{_f(_ts_row(data, 0.02), '.2f', 'none')} s. A larger Kp or a_v shortens the "
        "admissible T_s (K T_s < 1), a larger filter tau does not rescue it.")
    add(f"- The heading gain a_phi/T_s of eq. 4 is linearly unstable for a_phi > b/r = "
        f"{h['a_phi_max_discrete']:g} at any T_s; the paper's value works only through the "
        "wheel saturation, at the price of a permanent wiggle and saturated wheels. "
        "r a_phi / b < 1 is only the stability limit: a damping of 0.7 with the filter needs "
        f"K_h = 1/(4 0.7^2 tau) = {1 / (1.96 * p['tau']):.2f} 1/s, i.e. a_phi = K_h b T_s / r "
        f"= {ts * p['b'] / (1.96 * p['tau'] * p['r']):.3f} at T_s = {ts:g} s: a fixed heading "
        "gain instead of 1/T_s, and a heading filter faster than G_F, are the linear fixes.")
    add("- Rerun for other parameters: `python -m testbench.stability --set ttc.Kp=4 "
        "--set filter.tau=0.1 --ts 0.02 --out DIR`.")
    add("")
    return "\n".join(L)


def _observed_bracket(rows: list[dict]) -> tuple[float | None, float | None]:
    """(largest Ti observed unstable, next Ti) such that every Ti above is observed stable."""
    for i in range(len(rows) - 1, -1, -1):
        if not rows[i]["observed_stable"]:
            return (rows[i]["ti_s"], rows[i + 1]["ti_s"]) if i + 1 < len(rows) else (None, None)
    return None, None


def _ti_for_pm(data: dict, pm: float) -> float | None:
    """Smallest swept Ti from which on the discrete phase margin stays >= pm."""
    rows = data["margins"]
    for i, r in enumerate(rows):
        if all(q["phase_margin_deg"] is not None and q["phase_margin_deg"] >= pm
               for q in rows[i:]):
            return r["ti_s"]
    return None


def _rmse_note(data: dict) -> str:
    v = data["validation"]
    if not v:
        return ""
    paper = min(v, key=lambda x: abs(x["ti_s"] - data["ti_paper_s"]))
    big = v[-1]
    return (f" In the noise-free runs the RMS tracking error is {100 * paper['rmse_m']:.1f} cm "
            f"at Ti = {paper['ti_s']:g} s and {100 * big['rmse_m']:.1f} cm at Ti = "
            f"{big['ti_s']:.3g} s: on this path a larger Ti costs no accuracy.")


def _ts_row(data: dict, ts: float) -> float | None:
    for r in data["ts_sweep"]:
        if math.isclose(r["ts_s"], ts):
            return r["ti_crit_discrete_s"]
    return None
