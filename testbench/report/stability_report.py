"""Plots (matplotlib, Agg) and the Markdown report of `python -m testbench.stability`."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis import stability_model as sm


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
               title=f"validation runs, the given parameters (a_phi = "
                     f"{data['validation_a_phi']:g}), no noise, T_s = {p.T_s:g} s")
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


GM_OK_DB, PM_OK_DEG = 6.0, 30.0  # "comfortable" margins; below either: "thin"


def _margin_word(rec: dict) -> str:
    if not rec["stable"]:
        return "unstable"
    gm, pm = rec["gain_margin_db"], rec["phase_margin_deg"]
    ok = (gm is None or gm >= GM_OK_DB) and (pm is None or pm >= PM_OK_DEG)
    return "stable with comfortable margins" if ok else "stable but thin"


def _disagree(rows: list[dict]) -> list[dict]:
    return [v for v in rows if not v["within_10pct_of_crit"]
            and v["predicted_stable"] != v["observed_stable"]]


_LABEL = {"ti_s": "Ti", "ts_s": "T_s"}


def _list_disagree(rows: list[dict], key: str, unit: str = "s") -> str:
    return "; ".join(f"{_LABEL.get(key, key)} = {v[key]:.4g} {unit} (predicted "
                     f"{_yn(v['predicted_stable'])}, observed {_yn(v['observed_stable'])})"
                     for v in _disagree(rows))


def _compact_disagree(rows: list[dict], key: str) -> str:
    """'Ti = 0.33 and 0.42 s predicted stable, observed unstable', grouped by direction."""
    parts = []
    for pred in (True, False):
        xs = [f"{v[key]:.4g}" for v in _disagree(rows) if v["predicted_stable"] is pred]
        if xs:
            vals = xs[0] if len(xs) == 1 else ", ".join(xs[:-1]) + " and " + xs[-1]
            parts.append(f"{_LABEL.get(key, key)} = {vals} s predicted {_yn(pred)}, observed "
                         f"{_yn(not pred)}")
    return "; ".join(parts)


def _agreement(rows: list[dict], key: str, what: str) -> str:
    out = [v for v in rows if not v["within_10pct_of_crit"]]
    bad = _disagree(rows)
    if not bad:
        return (f"{what}: prediction and observation agree for all {len(out)} values further "
                "than 10 % from the critical Ti.")
    return (f"{what}: they **disagree for {len(bad)} of {len(out)}** values further than 10 % "
            f"from the critical Ti: {_list_disagree(rows, key)}.")


def _validation_summary(data: dict) -> list[str]:
    if not data["validation"]:
        return ["- **Validation:** not run (--no-validation)."]
    eng = data["validation_engine"]
    hstab = data["heading_loop"]["discrete"]["stable"]
    out = [
        f"- **Validation** (nonlinear closed loop, engine {eng}, no noise; criterion in "
        f"section 6) with the given parameters (a_phi = {data['validation_a_phi']:g}, heading "
        f"loop linearly {_yn(hstab)}). "
        + _agreement(data["validation"], "ti_s", "Over Ti") + " "
        + _agreement(data["validation_ts"], "ts_s", f"Over T_s at Ti = {data['ti_paper_s']:g} s")
        + _ts_cause(data["validation_ts"]),
    ]
    c = data.get("validation_clean_a_phi")
    if c:
        out.append(f"- **Check with a heading gain for which the heading loop alone is linearly "
                   f"stable** (a_phi = {c['a_phi']:g}), to separate the position loop from the "
                   "heading instability. "
                   + _clean_verdict(c, data["cross_track_loop"]["a_phi_scan"]))
    return out


def _ts_cause(rows: list[dict]) -> str:
    """Why the T_s rows outside the band disagree, from the direction of each disagreement."""
    bad = _disagree(rows)
    txt = []
    if any(not v["predicted_stable"] for v in bad):
        txt.append(" Predicted unstable, observed stable: the saturated loop has a lower "
                   "effective speed gain than r a_v (section 5).")
    if any(v["predicted_stable"] for v in bad):
        txt.append(" Predicted stable, observed unstable: the wheels saturate in the same "
                   "direction and the robot runs away, a mode the linear model lacks (section 6).")
    return "".join(txt)


def _clean_verdict(c: dict, scan: dict) -> str:
    """The secondary (clean a_phi) validation in one sentence, from its numbers."""
    ct = c["cross_track_loop"]
    rows = {"Ti": (c["validation"], "ti_s"), "T_s": (c["validation_ts"], "ts_s")}
    bad = {k: _disagree(r) for k, (r, _) in rows.items()}
    counts = "; ".join(
        (f"over {k} they **disagree for {len(bad[k])} of "
         f"{sum(not v['within_10pct_of_crit'] for v in r)}** values further than 10 % from the "
         f"critical Ti: {_compact_disagree(r, key)}") if bad[k] else
        (f"over {k} they agree for all {sum(not v['within_10pct_of_crit'] for v in r)} values "
         "further than 10 % from the critical Ti")
        for k, (r, key) in rows.items()) + "."
    if not any(bad.values()):
        return counts[0].upper() + counts[1:]
    scanned = (f"a_phi = {scan['a_phi_min']:g} to {scan['a_phi_max']:.3g}, {scan['n']} "
               f"values; smallest pole radius {scan['min_pole_radius']:.4f} at a_phi = "
               f"{scan['at_a_phi']:.3g}")
    if ct["stable"]:
        why = (f" The cross-track loop is linearly stable at this a_phi (pole radius "
               f"{ct['max_pole_radius']:.3f}), so these disagreements come from the saturation.")
    elif not scan["stable_any"]:
        why = (f" It still disagrees because the cross-track loop is unstable for any a_phi: "
               f"at this a_phi its pole radius is {ct['max_pole_radius']:.3f}, and no a_phi "
               f"of the scan makes it stable ({scanned}; section 4).")
    else:
        why = (f" The cross-track loop is linearly unstable at this a_phi (pole radius "
               f"{ct['max_pole_radius']:.3f}), though some a_phi of the scan makes it stable "
               f"({scanned}; section 4).")
    return counts[0].upper() + counts[1:] + why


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
    add(f"- **Position loop, sampled at T_s = {ts:g} s (as implemented):** "
        + (f"stable iff Ti > {cd:.4f} s. " if cd else
           "no Ti stabilises the loop at this T_s. ")
        + f"At the paper's Ti = {ti:g} s: {_yn(pd['stable'])}, max pole radius "
        f"{pd['max_pole_radius']:.4f}, gain margin {_f(pd['gain_margin_db'], '.1f')} dB, phase "
        f"margin {_f(pd['phase_margin_deg'], '.1f')} deg: {_margin_word(pd)}.")
    add(f"- **No Ti stabilises the position loop for T_s >= 1/(r a_v Kp) = "
        f"{data['ts_max_any_ti_s'] * 1000:.1f} ms**; the critical Ti rises steeply before that.")
    add(f"- **Heading loop (eq. 3-4):** the correction per step is r a_phi / b = "
        f"{h['gain_per_step']:.3f}. Sampled, the loop is linearly stable iff r a_phi / b < 1, "
        f"i.e. a_phi < b/r = {h['a_phi_max_discrete']:g}, for every T_s: with a_phi = "
        f"{p['a_phi']:g} it is **linearly {_yn(h['discrete']['stable'])} at every T_s**. "
        f"Continuous it is stable with damping {h['continuous']['damping']:.3f}."
        + (" In the nonlinear loop the +-15 rad/s saturation keeps the heading bounded as a "
           "broadband wiggle, not a clean limit cycle (section 4)."
           if not h["discrete"]["stable"] else ""))
    ct = data["cross_track_loop"]
    add(f"- **Cross-track loop** (the same PI on the lateral error, through the heading loop; "
        f"section 4): linearly {_yn(ct['user_a_phi']['stable'])} at a_phi = "
        f"{ct['user_a_phi']['a_phi']:g} (pole radius {ct['user_a_phi']['max_pole_radius']:.3f})"
        f" and {_yn(ct['clean_a_phi']['stable'])} at a_phi = {ct['clean_a_phi']['a_phi']:g} "
        f"(radius {ct['clean_a_phi']['max_pole_radius']:.3f}). Where it is unstable, "
        "assumptions 2-3 of the along-path model (heading follows phi_z, no saturation) fail "
        "on a curved path whatever the heading gain.")
    for line in _validation_summary(data):
        add(line)
    add(f"- Margin words: 'comfortable' means GM >= {GM_OK_DB:g} dB and PM >= {PM_OK_DEG:g} deg, "
        "'thin' a stable loop below either.")
    add("")

    add("## 1. Loop and assumptions\n")
    add("Signal chain per step T_s (testbench/loop/system.py): TTC (eq. 2-4, outputs at t_k from "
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
        f"implemented {_f(cd, '.5f') + ' s' if cd else 'none (no Ti stabilises it)'}, textbook ZOH "
        f"{_f(cz, '.5f') + ' s' if cz else 'none'}.\n")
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
        f"{hd['oscillation_rad_s']:.1f} rad/s and "
        f"{'growing' if hd['growth_per_s'] > 0 else 'decaying'} as e^({hd['growth_per_s']:.2f} t); "
        f"gain margin {_f(hd['gain_margin_db'], '.1f')} dB at the -180 deg crossing "
        f"{_f(hd['w_phase_crossover_rad_s'], '.1f')} rad/s (period "
        f"{2 * math.pi / hd['w_phase_crossover_rad_s']:.3f} s).\n")
    obs = h.get("observed")
    if obs:
        paper = [v for v in data["validation"] if math.isclose(v["ti_s"], ti)]
        rmse = f" (RMS {100 * paper[0]['rmse_m']:.1f} cm over the run)" if paper else ""
        peaks = ", ".join(f"{x:.2f}" for x in obs["heading_spectral_peaks_hz"])
        add(f"What the saturation does (nonlinear loop, a_phi = {p['a_phi']:g}, Ti = {ti:g} s, "
            "no noise, 5-25 s): the "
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
            f"bounded{rmse}: a bounded, broadband wiggle."
            + (" The saturation is what keeps this loop bounded: the linear analysis says "
               "plainly that a_phi is too large for any T_s." if not hd["stable"] else "")
            + "\n")

    ct = data["cross_track_loop"]
    sc = ct["a_phi_scan"]
    add("Cross-track loop. The along-path model assumes the heading follows phi_z. But the "
        "same PI acts on the lateral error e_y: it tilts v_z by Kp (e_y + e_yi/Ti)/|v_z| rad, "
        "the heading follows through the closed heading loop H(z) = L_h/(1 + L_h), and the "
        "robot at speed r a_v |v_z| moves sideways by r a_v |v_z| T_s per rad and step. |v_z| "
        "cancels: L_y(z) = C(z) H(z) r a_v T_s/(z - 1) (`cross_track_loop_discrete`), the gain "
        "r a_v Kp of the along-path loop behind the heading loop's lag. "
        + "; ".join(f"a_phi = {c['a_phi']:g}: closed-loop pole radius "
                    f"{c['max_pole_radius']:.4f}, {_yn(c['stable'])} (P only: "
                    f"{_yn(c['stable_p_only'])})" for c in (ct["user_a_phi"], ct["clean_a_phi"]))
        + (f". Scanned over a_phi = {sc['a_phi_min']:g} to {sc['a_phi_max']:.3g} ({sc['n']} "
           f"values, Ti = {ti:g} s) the smallest pole radius is {sc['min_pole_radius']:.4f} "
           f"(a_phi = {sc['at_a_phi']:.3g}): "
           + ("no a_phi of the scan makes the cross-track loop stable"
              if not sc["stable_any"] else "some a_phi of the scan make it stable"))
        + ". An unstable cross-track loop means that on a curved path any lateral error grows "
        "until the dead zone (3 cm while moving) and the wheel saturation bound it, so the "
        "heading does not follow phi_z and the wheels saturate even in the runs that stay "
        "on the path (column 'sat.' of section 6)."
        + _lowering_note(ct) + "\n")

    add("## 5. Saturation and the effective speed gain\n")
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
    add("")
    c = data.get("validation_clean_a_phi")
    for label, rows in ((f"the given a_phi = {data['validation_a_phi']:g}", data["validation"]),
                        (f"a_phi = {c['a_phi']:g}" if c else "", c["validation"] if c else [])):
        if not rows:
            continue
        lo, hi = _observed_bracket(rows)
        if lo is None or hi is None:
            add(f"Without noise at {label} no bracket of the observed boundary: "
                + ("every run was observed stable.\n" if all(v["observed_stable"] for v in rows)
                   else "the largest Ti run was observed unstable.\n"))
            continue
        fits = [f"{q['fraction']:g}" for q in data["effective_gain"]
                if (c := q["ti_crit_discrete_s"].get(f"{ts:g}")) is not None and lo <= c <= hi]
        side = ("below" if cd and hi <= cd else "above" if cd and lo >= cd else "around")
        add(f"Without noise at {label} the nonlinear loop at T_s = {ts:g} s turns unstable "
            f"between Ti = {lo:.3g} and {hi:.3g} s, {side} the predicted {_f(cd, '.3g', 'none')}"
            f" s; gain fractions whose Ti_crit falls in that bracket: "
            f"{', '.join(fits) or 'none of the listed'}.\n")

    add("## 6. Validation against the nonlinear closed loop\n")
    eng = data["validation_engine"]
    add("Runs: Scenario I's path and start, obstacles removed (the combiner passes the TTC "
        "through, the loop analysed), the full nonlinear blocks (dead zone, |v_z|, wrap, "
        f"saturation, arc kinematics), engine **{eng or 'none (not run)'}**, T_s = {ts:g} s. "
        f"Criterion: {data['validation_criterion']}\n")
    c = data.get("validation_clean_a_phi")
    if data["validation"]:
        hstab = data["heading_loop"]["discrete"]["stable"]
        txt = (f"**Primary: the given parameters** (a_phi = {data['validation_a_phi']:g}, "
               f"r a_phi / b = {data['validation_a_phi'] * p['r'] / p['b']:.2f}: heading loop "
               f"linearly {_yn(hstab)}), exactly as the analysis above uses them.")
        if c:
            txt += (f" **Secondary: a_phi = {c['a_phi']:g}**, a heading gain for which the "
                    f"heading loop alone is linearly stable (r a_phi / b = "
                    f"{c['heading_gain_per_step']:.2f} < 1, at every T_s, gain margin "
                    f"{-20 * math.log10(c['heading_gain_per_step']):.1f} dB to the Jury limit; "
                    "the damping-0.7 value of section 7 turns so slowly that the robot never "
                    "gets onto the path), everything else as given: it separates the position "
                    "loop from the heading instability. "
                    + _clean_verdict(c, data["cross_track_loop"]["a_phi_scan"]))
        add(txt + " Column 'sat.': fraction of the judged window with a wheel command beyond "
            "+-15 rad/s (assumption 3 needs 0).\n")
        blocks = [(f"the given parameters (a_phi = {data['validation_a_phi']:g})", data)]
        if c:
            blocks.append((f"secondary check, a_phi = {c['a_phi']:g}", c))
        for label, blk in blocks:
            add(f"Over Ti, {label}, measurement noise off:\n")
            add("| Ti [s] | Ti / Ti_crit | predicted | observed | RMS error window [m] | "
                "sat. | agree |")
            add("|---:|---:|:---:|:---:|---:|---:|:---:|")
            for v in blk["validation"]:
                add(f"| {v['ti_s']:.4g} | {v['ti_s'] / cd if cd else math.nan:.2f} | "
                    f"{_yn(v['predicted_stable'])} | {_yn(v['observed_stable'])} | "
                    f"{_f(v['rms_error_window_m'], '.3g')} | "
                    f"{_f(v['saturated_window_fraction'], '.2f')} | {_agree_cell(v)} |")
            add("\n" + _agreement(blk["validation"], "ti_s", "Outcome") + "\n")
            add(f"Over T_s at Ti = {ti:g} s, {label} (noise off; noisy seeds as S/U):\n")
            add("| T_s [s] | Ti_crit [s] | Ti / Ti_crit | predicted | observed | with noise | "
                "agree |")
            add("|---:|---:|---:|:---:|:---:|:---|:---:|")
            for v in blk["validation_ts"]:
                add(f"| {v['ts_s']:g} | {_f(v['ti_crit_discrete_s'], '.3f', 'none')} | "
                    f"{_f(v['ti_over_crit'], '.2f', '-')} | {_yn(v['predicted_stable'])} | "
                    f"{_yn(v['observed_stable'])} | "
                    + ", ".join("S" if x else "U" for x in v["observed_stable_noisy"])
                    + f" | {_agree_cell(v)} |")
            add("\n" + _agreement(blk["validation_ts"], "ts_s", "Outcome") + "\n")
        add(_why_disagree(data))
    if data["validation_noisy"]:
        seeds = data["validation_noisy"][0]["seeds"]
        add(f"With the paper's measurement noise (1 cm, 1 deg), seeds {seeds}, observed stable "
            "per seed (S/U):\n")
        cn = c["validation_noisy"] if c else []
        add(f"| Ti [s] | Ti / Ti_crit | predicted | given a_phi = {data['validation_a_phi']:g} |"
            + (f" a_phi = {c['a_phi']:g} |" if cn else ""))
        add("|---:|---:|:---:|:---|" + (":---|" if cn else ""))
        for n, v in enumerate(data["validation_noisy"]):
            add(f"| {v['ti_s']:.4g} | {v['ti_s'] / cd if cd else math.nan:.2f} | "
                f"{_yn(v['predicted_stable'])} | "
                + ", ".join("S" if x else "U" for x in v["observed_stable"]) + " |"
                + (" " + ", ".join("S" if x else "U" for x in cn[n]["observed_stable"]) + " |"
                   if cn else ""))
        add("\nNear the critical value the outcome with noise depends on the noise "
            "realisation: the runaway (both wheels saturated forward, steering lost) is an "
            "attractor that a disturbance can trigger or avoid.\n")
    if "validation" in figs:
        add(f"![validation runs]({figs['validation']})\n")

    add("## 7. What it means for choosing T_i and T_s\n")
    if cd:
        add(f"- Keep **Ti well above tau = {p['tau']:g} s** and above the sampled critical "
            f"value ({cd:.3f} s at T_s = {ts:g} s). The paper's warning that a smaller Ti 'may "
            "lead to instability' is this boundary: below it the along-path error oscillates "
            "with growing amplitude, the integral winds up, both wheels saturate forward and "
            "the robot drives off.")
    else:
        add(f"- **No Ti stabilises the loop at this T_s** ({ts:g} s >= 1/(r a_v Kp) = "
            f"{data['ts_max_any_ti_s']:.4f} s): lower T_s, Kp or a_v first.")
    t15 = _ti_for_pm(data, 15.0)
    add(f"- The given Ti = {ti:g} s is {_margin_word(pd)} at T_s = {ts:g} s (gain margin "
        f"{_f(pd['gain_margin_db'], '.1f')} dB, phase margin "
        f"{_f(pd['phase_margin_deg'], '.1f')} deg). "
        + (f"For a phase margin of 15 deg or more choose Ti >= {t15:.2g} s (section 2)."
           if t15 is not None else
           "No swept Ti reaches a phase margin of 15 deg at this T_s (section 2).")
        + _rmse_note(data))
    t02 = _ts_row(data, 0.02)
    add(f"- **T_s must stay well below 1/(r a_v Kp) = {data['ts_max_any_ti_s'] * 1000:.1f} ms**"
        + (f"; at T_s = 0.02 s Ti_crit is already {t02:.2f} s" if t02 is not None else "")
        + ". A larger Kp or a_v shortens the admissible T_s (K T_s < 1), a larger filter tau "
        "does not rescue it.")
    if not h["discrete"]["stable"]:
        add(f"- The heading gain a_phi/T_s of eq. 4 is linearly unstable for a_phi > b/r = "
            f"{h['a_phi_max_discrete']:g} at any T_s; a_phi = {p['a_phi']:g} works only through "
            "the wheel saturation, at the price of a permanent wiggle and saturated wheels.")
    add("- r a_phi / b < 1 is only the heading loop's stability limit: a damping of 0.7 with "
        f"the filter needs K_h = 1/(4 0.7^2 tau) = {1 / (1.96 * p['tau']):.2f} 1/s, i.e. a_phi "
        f"= K_h b T_s / r = {ts * p['b'] / (1.96 * p['tau'] * p['r']):.3f} at T_s = {ts:g} s. "
        "The cross-track loop (section 4) needs the opposite, a heading much faster than "
        "r a_v Kp; with the filter G_F in the heading path no a_phi gives both. A heading "
        "filter faster than G_F, or a lower Kp, are the linear fixes.")
    add("- Rerun for other parameters: `python -m testbench.stability --set ttc.Kp=4 "
        "--set filter.tau=0.1 --ts 0.02 --out DIR`.")
    add("")
    return "\n".join(L)


def _lowering_note(ct: dict) -> str:
    u, c = ct["user_a_phi"], ct["clean_a_phi"]
    if math.isclose(u["a_phi"], c["a_phi"]):
        return ""
    d = "lowers" if c["max_pole_radius"] < u["max_pole_radius"] else "raises"
    return (f" Going from a_phi = {u['a_phi']:g} to {c['a_phi']:g} {d} the cross-track pole "
            f"radius from {u['max_pole_radius']:.4f} to {c['max_pole_radius']:.4f}"
            + (", but not below 1." if not c["stable"] else ", to below 1."))


def _agree_cell(v: dict) -> str:
    if v["predicted_stable"] == v["observed_stable"]:
        return "yes"
    return "no (within 10 %)" if v["within_10pct_of_crit"] else "**no**"


def _why_disagree(data: dict) -> str:
    """Why the tables disagree, from which direction they disagree in."""
    c = data.get("validation_clean_a_phi") or {"validation": [], "validation_ts": []}
    rows = (data["validation"] + data["validation_ts"] + c["validation"] + c["validation_ts"])
    bad = _disagree(rows)
    if not bad:
        return ("All runs further than 10 % from the critical Ti agree with the prediction.\n")
    txt = []
    if any(v["predicted_stable"] for v in bad):
        txt.append("Predicted stable, observed unstable: the along-path loop is lightly damped "
                   "near its boundary, its oscillation drives both wheels into saturation in "
                   "the same direction, and with a small heading gain the steering term "
                   "a_phi dphi/T_s can no longer pull them apart: the robot loses the path and "
                   "runs away. The linear model has no such mode (assumptions 2-3).")
    if any(not v["predicted_stable"] for v in bad):
        txt.append("Predicted unstable, observed stable: with the saturated heading loop most "
                   "steps have one or both wheels at +-15 rad/s, so the effective speed gain is "
                   "below r a_v (section 5) and the saturated loop survives where the linear "
                   "loop with the full gain is unstable. The saturation is not modelled, so "
                   "these disagreements are outside what the linearisation can predict.")
    return " ".join(txt) + "\n"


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
    if not data["validation"]:
        return ""
    v = data["validation"]
    paper = min(v, key=lambda x: abs(x["ti_s"] - data["ti_paper_s"]))
    big = v[-1]
    if not (math.isfinite(paper["rmse_m"]) and math.isfinite(big["rmse_m"])):
        return ""
    verdict = ("on this path a larger Ti costs no accuracy" if big["rmse_m"] <= 1.1 *
               paper["rmse_m"] else "on this path a larger Ti costs accuracy")
    return (f" In the noise-free runs with the given parameters the RMS tracking error is "
            f"{100 * paper['rmse_m']:.1f} cm at Ti = {paper['ti_s']:g} s and "
            f"{100 * big['rmse_m']:.1f} cm at Ti = {big['ti_s']:.3g} s: {verdict}.")


def _ts_row(data: dict, ts: float) -> float | None:
    for r in data["ts_sweep"]:
        if math.isclose(r["ts_s"], ts):
            return r["ti_crit_discrete_s"]
    return None
