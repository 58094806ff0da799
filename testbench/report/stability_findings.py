"""The findings of the stability report as plain values, from `stability.json`'s data.

Every number the report derives (a ratio, a percentage, a bracket) and every decision
it takes (which verdict, which explanation applies) is made here, so that it can be
tested without reading prose. The wording is in `templates/stability*.md.j2`; a verdict
reaches the template as a short word or a flag.
"""

from __future__ import annotations

import math
from typing import Any

GM_OK_DB, PM_OK_DEG = 6.0, 30.0  # "comfortable" margins; below either: "thin"
PM_ADVICE_DEG = 15.0  # section 7: the smallest Ti with at least this phase margin
TS_EXAMPLE_S = 0.02  # section 7: Ti_crit at this T_s shows how fast it rises


def _finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)


def margin_verdict(rec: dict) -> str:
    """'unstable', 'comfortable' (GM >= GM_OK_DB and PM >= PM_OK_DEG) or 'thin'."""
    if not rec["stable"]:
        return "unstable"
    gm, pm = rec["gain_margin_db"], rec["phase_margin_deg"]
    ok = (gm is None or gm >= GM_OK_DB) and (pm is None or pm >= PM_OK_DEG)
    return "comfortable" if ok else "thin"


def _disagree(rows: list[dict]) -> list[dict]:
    """Runs outside the 10 % band around Ti_crit whose outcome the linear model got wrong."""
    return [v for v in rows if not v["within_10pct_of_crit"]
            and v["predicted_stable"] != v["observed_stable"]]


def agreement(rows: list[dict], key: str) -> dict[str, Any]:
    """Prediction against observation over one sweep (`key`: 'ti_s' or 'ts_s').

    `n`: runs outside the band; `bad`: the disagreeing ones in sweep order; `groups`: the
    disagreeing values grouped by prediction (stable first); `pred_stable`,
    `pred_unstable`: whether some disagreement goes that way."""
    bad = _disagree(rows)
    groups = [{"predicted": pred, "xs": [v[key] for v in bad if v["predicted_stable"] is pred]}
              for pred in (True, False)]
    return {"n": sum(not v["within_10pct_of_crit"] for v in rows),
            "bad": [{"x": v[key], "predicted": v["predicted_stable"],
                     "observed": v["observed_stable"]} for v in bad],
            "groups": [g for g in groups if g["xs"]],
            "pred_stable": any(v["predicted_stable"] for v in bad),
            "pred_unstable": any(not v["predicted_stable"] for v in bad)}


def agree_cell(v: dict) -> str:
    """'yes', 'near' (disagrees within 10 % of Ti_crit) or 'no'."""
    if v["predicted_stable"] == v["observed_stable"]:
        return "yes"
    return "near" if v["within_10pct_of_crit"] else "no"


def _clean_verdict(c: dict, scan: dict) -> str:
    """Why the clean-a_phi check disagrees: 'agree', 'saturation' (cross-track loop
    stable), 'unstable_any' (no a_phi of the scan helps) or 'unstable_here'."""
    if not (_disagree(c["validation"]) or _disagree(c["validation_ts"])):
        return "agree"
    if c["cross_track_loop"]["stable"]:
        return "saturation"
    return "unstable_here" if scan["stable_any"] else "unstable_any"


def _clean(data: dict) -> dict[str, Any] | None:
    """The check with a heading gain whose heading loop alone is stable, if it ran."""
    c = data.get("validation_clean_a_phi")
    if not c:
        return None
    return {"a_phi": c["a_phi"], "gain_per_step": c["heading_gain_per_step"],
            "jury_margin_db": -20 * math.log10(c["heading_gain_per_step"]),
            "ct_radius": c["cross_track_loop"]["max_pole_radius"],
            "verdict": _clean_verdict(c, data["cross_track_loop"]["a_phi_scan"]),
            "ti": agreement(c["validation"], "ti_s"), "ts": agreement(c["validation_ts"], "ts_s")}


def _lowering(ct: dict) -> dict[str, Any] | None:
    """How the cross-track pole radius moves from the given to the clean a_phi."""
    u, c = ct["user_a_phi"], ct["clean_a_phi"]
    if math.isclose(u["a_phi"], c["a_phi"]):
        return None
    return {"from_a_phi": u["a_phi"], "to_a_phi": c["a_phi"],
            "from_radius": u["max_pole_radius"], "to_radius": c["max_pole_radius"],
            "lowers": c["max_pole_radius"] < u["max_pole_radius"], "below_one": c["stable"]}


def _heading(data: dict) -> dict[str, Any]:
    """Section 4: the heading loop with its period and, from the runs, what the saturation
    makes of it."""
    h, ti = data["heading_loop"], data["ti_paper_s"]
    w180 = h["discrete"]["w_phase_crossover_rad_s"]
    obs = h.get("observed")
    observed = None
    if obs:
        paper = [v for v in data["validation"] if math.isclose(v["ti_s"], ti)]
        observed = {"sat_any_pct": 100 * obs["saturated_any_fraction"],
                    "sat_both_pct": 100 * obs["saturated_both_fraction"],
                    "within_30deg_pct": 100 * obs["heading_within_30deg_fraction"],
                    "backwards_pct": 100 * obs["heading_backwards_fraction"],
                    "peaks_hz": obs["heading_spectral_peaks_hz"],
                    "rmse_cm": 100 * paper[0]["rmse_m"] if paper else None}
    return {**h, "period_s": 2 * math.pi / w180 if w180 else None,
            "w180_hz": w180 / (2 * math.pi) if w180 else None,
            "growing": h["discrete"]["growth_per_s"] > 0, "observed": observed}


def _observed_bracket(rows: list[dict]) -> tuple[float | None, float | None]:
    """(largest Ti observed unstable, next Ti) such that every Ti above is observed stable."""
    for i in range(len(rows) - 1, -1, -1):
        if not rows[i]["observed_stable"]:
            return (rows[i]["ti_s"], rows[i + 1]["ti_s"]) if i + 1 < len(rows) else (None, None)
    return None, None


def _bracket(data: dict, rows: list[dict], given: bool, a_phi: float) -> dict[str, Any]:
    """Where the nonlinear loop turns unstable over Ti, against the predicted Ti_crit and
    the gain fractions of section 5 whose Ti_crit falls in that bracket."""
    lo, hi = _observed_bracket(rows)
    cd, key = data["ti_crit_discrete_s"], f"{data['ts_s']:g}"
    out: dict[str, Any] = {"given": given, "a_phi": a_phi,
                           "found": lo is not None and hi is not None,
                           "all_stable": all(v["observed_stable"] for v in rows)}
    if out["found"]:
        crits = [(q["fraction"], q["ti_crit_discrete_s"].get(key)) for q in data["effective_gain"]]
        out.update(lo=lo, hi=hi, fits=[k for k, c in crits if c is not None and lo <= c <= hi],
                   side="below" if cd and hi <= cd else "above" if cd and lo >= cd else "around")
    return out


def _saturation(data: dict) -> dict[str, Any]:
    """Section 5: Ti_crit for reduced speed gains and the observed boundary of each set."""
    c = data.get("validation_clean_a_phi")
    sets = [(data["validation"], True, data["validation_a_phi"])]
    if c:
        sets.append((c["validation"], False, c["a_phi"]))
    return {"ts_keys": list(data["effective_gain"][0]["ti_crit_discrete_s"]),
            "gain_rows": data["effective_gain"],
            "brackets": [_bracket(data, rows, given, a_phi) for rows, given, a_phi in sets if rows]}


def _ratio(ti: float, cd: float | None) -> float:
    return ti / cd if cd else math.nan


def _block(blk: dict, cd: float | None, given: bool, a_phi: float) -> dict[str, Any]:
    """One validated parameter set of section 6: its tables over Ti and T_s."""
    return {"given": given, "a_phi": a_phi,
            "ti_rows": [{**v, "ratio": _ratio(v["ti_s"], cd), "agree": agree_cell(v)}
                        for v in blk["validation"]],
            "ts_rows": [{**v, "agree": agree_cell(v)} for v in blk["validation_ts"]],
            "ti": agreement(blk["validation"], "ti_s"),
            "ts": agreement(blk["validation_ts"], "ts_s")}


def _validation(data: dict) -> dict[str, Any]:
    """Section 6 and the summary's validation items: the given parameters first, then the
    clean-a_phi check if it ran; which way the disagreements of all tables go."""
    cd, a_phi = data["ti_crit_discrete_s"], data["validation_a_phi"]
    c = data.get("validation_clean_a_phi")
    blocks = [_block(data, cd, True, a_phi)] + ([_block(c, cd, False, c["a_phi"])] if c else [])
    bad = _disagree([r for b in (data, c or {}) for k in ("validation", "validation_ts")
                     for r in b.get(k, [])])
    noisy_clean = c["validation_noisy"] if c else []
    noisy = [{**v, "ratio": _ratio(v["ti_s"], cd),
              "clean": noisy_clean[n]["observed_stable"] if noisy_clean else None}
             for n, v in enumerate(data["validation_noisy"])]
    return {"run": bool(data["validation"]), "engine": data["validation_engine"],
            "criterion": data["validation_criterion"], "a_phi": a_phi,
            "heading_gain_per_step": a_phi * data["params"]["r"] / data["params"]["b"],
            "blocks": blocks, "ti": blocks[0]["ti"], "ts": blocks[0]["ts"],
            "any_pred_stable": any(v["predicted_stable"] for v in bad),
            "any_pred_unstable": any(not v["predicted_stable"] for v in bad),
            "noisy": noisy, "has_noisy_clean": bool(noisy_clean),
            "seeds": noisy[0]["seeds"] if noisy else None}


def _ti_for_pm(rows: list[dict], pm: float) -> float | None:
    """Smallest swept Ti from which on the discrete phase margin stays >= pm."""
    for i, r in enumerate(rows):
        if all(q["phase_margin_deg"] is not None and q["phase_margin_deg"] >= pm
               for q in rows[i:]):
            return r["ti_s"]
    return None


def _rmse(data: dict) -> dict[str, Any] | None:
    """RMS error of the noise-free runs at the paper's Ti and at the largest Ti."""
    v = data["validation"]
    if not v:
        return None
    paper = min(v, key=lambda x: abs(x["ti_s"] - data["ti_paper_s"]))
    big = v[-1]
    if not (_finite(paper["rmse_m"]) and _finite(big["rmse_m"])):
        return None
    return {"paper_ti": paper["ti_s"], "paper_cm": 100 * paper["rmse_m"], "big_ti": big["ti_s"],
            "big_cm": 100 * big["rmse_m"], "costs": big["rmse_m"] > 1.1 * paper["rmse_m"]}


def _ts_row(data: dict, ts: float) -> float | None:
    """Ti_crit of the T_s sweep at `ts`, None if the sweep has no such T_s."""
    for r in data["ts_sweep"]:
        if math.isclose(r["ts_s"], ts):
            return r["ti_crit_discrete_s"]
    return None


def _choosing(data: dict) -> dict[str, Any]:
    """Section 7's advice: the Ti for a phase margin, what a larger Ti costs, how fast
    Ti_crit rises with T_s, the a_phi for a damped heading loop."""
    p, ts = data["params"], data["ts_s"]
    # Damping 0.7 of K_h/(s (tau s + 1)) needs K_h = 1/(4 0.7^2 tau) = 1/(1.96 tau).
    return {"ti_for_pm": _ti_for_pm(data["margins"], PM_ADVICE_DEG), "pm_advice": PM_ADVICE_DEG,
            "rmse": _rmse(data), "ts_example": TS_EXAMPLE_S,
            "ti_crit_at_example": _ts_row(data, TS_EXAMPLE_S),
            "K_h_damped": 1 / (1.96 * p["tau"]),
            "a_phi_damped": ts * p["b"] / (1.96 * p["tau"] * p["r"])}


def report_context(data: dict, figs: dict[str, str]) -> dict[str, Any]:
    """The context of `stability_report.md.j2`: `data` (stability.json) as plain values
    with the derived numbers and verdicts of every section."""
    p, pd = data["params"], data["paper_ti"]["discrete"]
    ct = data["cross_track_loop"]
    mc = data.get("model_check")
    return {
        "p": p, "ts": data["ts_s"], "ti": data["ti_paper_s"], "figs": figs,
        "cd": data["ti_crit_discrete_s"], "cc": data["ti_crit_continuous_s"],
        "cz": data["ti_crit_zoh_s"], "cc_closed_form": data["ti_crit_continuous_closed_form_s"],
        "ts_max": data["ts_max_any_ti_s"], "ts_max_ms": 1000 * data["ts_max_any_ti_s"],
        "w_at_tau": math.sqrt(p["K_per_s"] / p["tau"]),
        "pd": {**pd, "verdict": margin_verdict(pd)}, "gm_ok": GM_OK_DB, "pm_ok": PM_OK_DEG,
        "model_check": {**mc, "span": mc["path"].split(", ")[-1]} if mc else None,
        "margins": data["margins"], "ts_sweep": data["ts_sweep"],
        "h": _heading(data), "ct": ct, "scan": ct["a_phi_scan"], "lowering": _lowering(ct),
        "sat": _saturation(data), "val": _validation(data), "clean": _clean(data),
        "choose": _choosing(data),
    }


__all__ = ["GM_OK_DB", "PM_OK_DEG", "agree_cell", "agreement", "margin_verdict",
           "report_context"]
