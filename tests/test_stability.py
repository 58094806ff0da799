"""Stability analysis of the linearised PI loop (testbench.stability*): closed forms by hand,
an independent numpy computation of the sampled loop, the simulator check and the CLI."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from testbench import stability as stability_cli
from testbench.analysis import stability as st
from testbench.analysis import stability_model as sm

from .fmu_support import built_fmus

P = sm.LoopParams()


def _char_poly_discrete(p: sm.LoopParams, ti: float) -> np.ndarray:
    """By hand: Ti (z-1)^2 (z-a) + K T (1-a) (Ti (z-1) + T), coefficients of z^3..z^0."""
    a, T, K = math.exp(-p.T_s / p.tau), p.T_s, p.r * p.a_v * p.Kp
    c = K * T * (1.0 - a)
    return np.array([ti, -ti * (2.0 + a), ti * (1.0 + 2.0 * a) + c * ti,
                     -ti * a + c * (T - ti)])


def _numpy_ti_crit(p: sm.LoopParams) -> float:
    """Independent bisection on the hand-derived polynomial's largest root radius."""
    def radius(ti: float) -> float:
        return float(np.max(np.abs(np.roots(_char_poly_discrete(p, ti)))))

    lo, hi = 0.01, 10.0
    assert radius(lo) > 1.0 > radius(hi)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(mid) > 1.0 else (lo, mid)
    return hi


@pytest.mark.parametrize("kw", [{}, {"Kp": 2.0}, {"Kp": 20.0, "tau": 0.05},
                                {"a_v": 30.0, "r": 0.1, "tau": 0.5}])
def test_continuous_ti_crit_is_routh_closed_form(kw: dict) -> None:
    # tau Ti s^3 + Ti s^2 + K Ti s + K: Routh needs Ti * K Ti > tau Ti * K, i.e. Ti > tau.
    p = replace(P, **kw)
    assert sm.ti_crit(p, sm.position_loop_continuous) == pytest.approx(p.tau, rel=1e-8)
    # The closed form against the hand polynomial: numpy's roots and the Routh array's first
    # column (a3, a2, (a2 a1 - a3 a0)/a2, a0) count the same right-half-plane poles, two just
    # below it and none just above it.
    ti_c = sm.ti_crit_routh(p)
    for factor, n_unstable in ((0.5, 2), (0.999, 2), (1.001, 0), (3.0, 0)):
        ti = factor * ti_c
        a3, a2, a1, a0 = p.tau * ti, ti, p.K * ti, p.K
        col = [a3, a2, (a2 * a1 - a3 * a0) / a2, a0]
        sign_changes = sum(1 for u, v in zip(col, col[1:]) if u * v < 0)
        rhp = sum(1 for z in np.roots([a3, a2, a1, a0]) if z.real > 0)
        assert sign_changes == rhp == n_unstable, (factor, ti)
    # At Ti = tau the poles sit on the imaginary axis at +-j sqrt(K/tau).
    poles = sm.closed_loop_poles(sm.position_loop_continuous(p.with_ti(p.tau)))
    w = max(abs(z.imag) for z in poles)
    assert w == pytest.approx(math.sqrt(p.K / p.tau), rel=1e-6)
    assert max(z.real for z in poles) == pytest.approx(0.0, abs=1e-6 * w)


@pytest.mark.parametrize("ts", [0.002, 0.01, 0.02, 0.03])
def test_discrete_ti_crit_against_numpy_roots(ts: float) -> None:
    p = P.with_ts(ts)
    assert sm.ti_crit(p, sm.position_loop_discrete) == pytest.approx(_numpy_ti_crit(p),
                                                                     rel=1e-7)
    for ti in (0.2, 0.5, 2.0):
        ours = np.sort_complex(sm.closed_loop_poles(sm.position_loop_discrete(p.with_ti(ti))))
        hand = np.sort_complex(np.roots(_char_poly_discrete(p, ti)))
        ss = np.sort_complex(np.linalg.eigvals(sm.closed_loop_state_space(p.with_ti(ti)).A))
        assert np.allclose(ours, hand, atol=1e-9) and np.allclose(ss, hand, atol=1e-9)


def test_paper_values() -> None:
    assert sm.ti_crit(P, sm.position_loop_discrete) == pytest.approx(0.27676, abs=1e-4)
    rec = sm.loop_record(sm.position_loop_discrete(P))
    assert rec["stable"] and rec["max_pole_radius"] == pytest.approx(0.99167, abs=1e-4)


def test_no_ti_stabilises_beyond_one_over_k() -> None:
    # Ti -> infinity: (z-1)(z-a) + K T (1-a), product of roots a + K T (1-a) < 1 iff K T < 1.
    t_max = sm.ts_max_proportional(P)
    assert t_max == pytest.approx(1.0 / (0.06 * 66.68 * 6.0))
    assert sm.ti_crit(P.with_ts(0.97 * t_max), sm.position_loop_discrete) is not None
    assert sm.ti_crit(P.with_ts(1.03 * t_max), sm.position_loop_discrete) is None


@pytest.mark.parametrize("ts", [0.002, 0.01, 0.05])
def test_heading_loop_jury(ts: float) -> None:
    # z^2 - (1+a) z + a + (r a_phi/b)(1-a): complex roots with |z|^2 = a + (r a_phi/b)(1-a).
    p = P.with_ts(ts)
    a = math.exp(-ts / p.tau)
    poles = sm.closed_loop_poles(sm.heading_loop_discrete(p))
    assert np.max(np.abs(poles)) ** 2 == pytest.approx(a + p.heading_gain_per_step * (1 - a))
    assert not sm.loop_record(sm.heading_loop_discrete(p))["stable"]  # paper: 3.734 > 1
    for a_phi, stable in ((0.98 * p.b / p.r, True), (1.02 * p.b / p.r, False)):
        q = replace(p, a_phi=a_phi)
        assert sm.loop_record(sm.heading_loop_discrete(q))["stable"] is stable
    assert sm.loop_record(sm.heading_loop_continuous(p))["stable"]


def test_margins_agree_with_python_control() -> None:
    import control

    loop = sm.position_loop_discrete(P)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(
        control.frd(loop, np.geomspace(1e-2, math.pi / P.T_s * 0.9999, 4000)))
    m = sm.margins(loop)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=1e-3)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-3)
    assert m.w_phase_crossover == pytest.approx(wpc, rel=1e-3)
    assert m.w_gain_crossover == pytest.approx(wgc, rel=1e-3)
    cont = sm.margins(sm.position_loop_continuous(P))
    assert math.isinf(cont.gain_margin_db)
    # Continuous PM = atan(Ti wc) - atan(tau wc) at the gain crossover.
    wc = cont.w_gain_crossover
    assert cont.phase_margin_deg == pytest.approx(
        math.degrees(math.atan(P.Ti * wc) - math.atan(P.tau * wc)), rel=1e-6)


def test_discrete_model_equals_direct_simulator() -> None:
    """Where the linearisation is exact (straight, aligned, no noise, d0 = 0, unsaturated)
    the state-space model from the block equations reproduces the simulator."""
    res = st.model_check(P, {}, st.engine_simulate("direct"))
    assert res["unsaturated"] and res["max_lateral_m"] == 0.0
    assert res["max_abs_diff_m"] < 1e-9


def test_observed_criterion() -> None:
    # judged over the 10 s before the reference stops (T_travel = 30 s), not the rest phase
    t = np.arange(0.0, 35.001, 0.01)
    assert st.judge(t, 0.03 + 0.01 * np.sin(7 * t), 30.0)["observed_stable"]
    assert not st.judge(t, 0.9 * np.maximum(t - 20.0, 0.0), 30.0)["observed_stable"]  # runaway
    grow = 0.004 * np.exp(0.4 * (t - 20.0)) * (1 + np.sin(10 * t))  # growing, RMS < 0.15 m
    res = st.judge(t, grow, 30.0)
    assert res["rms_error_window_m"] < st.E_RMS_MAX_M and not res["observed_stable"]
    big = st.judge(t, np.where(t < 30.0, 0.2, 0.01), 30.0)  # bounded but too large in motion
    assert not big["observed_stable"]
    # an error that is large while moving and small at rest is judged while moving
    assert not st.judge(t, np.where(t < 30.0, 0.3 + 0.0 * t, 0.02), 30.0)["observed_stable"]


def test_cross_track_loop_matches_hand_polynomial() -> None:
    # L_y = C H g T/(z-1), H = Lh/(1+Lh): char. poly Ti(z-1)^2 D_h + Kp g T N_h (Ti(z-1)+T)
    for a_phi in (1.0, P.a_phi):
        p = replace(P, a_phi=a_phi)
        a, T = p.a, p.T_s
        n_h = p.heading_gain_per_step * (1 - a)
        d_h = np.polyadd(np.polymul([1, -1], [1, -a]), [n_h])
        hand = np.polyadd(np.polymul(p.Ti * np.polymul([1, -1], [1, -1]), d_h),
                          p.Kp * p.g * T * n_h * np.array([p.Ti, T - p.Ti]))
        rec = sm.cross_track_record(p)
        assert rec["max_pole_radius"] == pytest.approx(np.max(np.abs(np.roots(hand))), rel=1e-6)
        assert not rec["stable"]  # unstable for the clean and the paper's heading gain


@pytest.fixture(scope="module")
def cli_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("stability")
    # the validation runs go through the FMUs under the fmpy master (the default)
    assert stability_cli.main(["--ts-sweep", "0.01", "0.05", "--validate-ts", "0.01", "0.05",
                    "--seeds", "1", "--fmu-dir", str(built_fmus().popitem()[1].parent),
                    "--out", str(out)]) == 0
    return out


def test_cli_writes_json_report_and_plots(cli_out: Path) -> None:
    data = json.loads((cli_out / "stability.json").read_text())
    assert data["ts_s"] == 0.01
    assert data["ti_crit_continuous_s"] == pytest.approx(0.2, rel=1e-8)
    assert data["ti_crit_discrete_s"] == pytest.approx(_numpy_ti_crit(P), rel=1e-7)
    assert data["margins"] and all(
        set(m) >= {"ti_s", "gain_margin_db", "phase_margin_deg", "stable"}
        for m in data["margins"])
    assert data["validation"] and all(
        set(v) >= {"ti_s", "predicted_stable", "observed_stable"} for v in data["validation"])
    tis = [v["ti_s"] for v in data["validation"]]
    crit = data["ti_crit_discrete_s"]
    assert min(tis) < 0.9 * crit and max(tis) > 1.1 * crit  # both sides
    for name in data["figures"].values():
        assert (cli_out / name).stat().st_size > 1000
    assert {"bode_nyquist", "pole_map", "margins_vs_ti"} <= set(data["figures"])
    report = (cli_out / "report.md").read_text()
    assert "Routh" in report and "r a_phi / b < 1" in report and "pole_map.png" in report


def _disagree(rows: list[dict]) -> list[dict]:
    return [v for v in rows if not v["within_10pct_of_crit"]
            and v["predicted_stable"] != v["observed_stable"]]


def test_validation_tables_and_engine(cli_out: Path) -> None:
    data = json.loads((cli_out / "stability.json").read_text())
    assert data["validation_engine"] == "fmpy"
    # primary: the given (paper's) parameters exactly, a_phi = 9.335
    assert data["validation_a_phi"] == pytest.approx(P.a_phi)
    assert all(v["a_phi"] == pytest.approx(P.a_phi) for v in data["validation"])
    assert "validation_user_a_phi" not in data and "validation_user_a_phi_value" not in data
    # secondary: the heading gain for which the heading loop alone is linearly stable
    clean = data["validation_clean_a_phi"]
    assert clean["a_phi"] == pytest.approx(1.0) and clean["heading_linearly_stable"]
    assert all(v["a_phi"] == pytest.approx(1.0) for v in clean["validation"])
    crit = data["ti_crit_discrete_s"]
    for rows in (data["validation"], clean["validation"]):
        assert len([v for v in rows if abs(v["ti_s"] / crit - 1.0) > 0.10]) >= 6
        assert all(v["within_10pct_of_crit"] == (abs(v["ti_s"] / crit - 1.0) <= 0.10)
                   for v in rows)
    # The requirement: with the given parameters the Ti table agrees with the
    # prediction for every Ti further than 10 % from Ti_crit.
    assert not _disagree(data["validation"]), _disagree(data["validation"])
    # every disagreement (primary T_s table, both secondary tables) is counted in the summary
    report = (cli_out / "report.md").read_text()
    summary = report.split("## 1.")[0]
    for rows in (data["validation"], data["validation_ts"], clean["validation"],
                 clean["validation_ts"]):
        bad = _disagree(rows)
        out = [v for v in rows if not v["within_10pct_of_crit"]]
        phrase = (f"disagree for {len(bad)} of {len(out)}" if bad else
                  f"agree for all {len(out)}")
        assert phrase in summary, phrase
    assert "with the given parameters" in summary
    if _disagree(clean["validation"]) or _disagree(clean["validation_ts"]):
        assert "cross-track loop is unstable for any a_phi" in summary


def test_secondary_only_when_the_given_heading_loop_is_unstable() -> None:
    assert st.clean_a_phi(P) == pytest.approx(1.0)  # paper: r a_phi / b = 3.73 >= 1
    assert st.clean_a_phi(replace(P, a_phi=2.0)) == 2.0  # already stable: no second block
    scan = sm.cross_track_a_phi_scan(P)
    assert not scan["stable_any"] and scan["min_pole_radius"] > 1.0
    assert scan["a_phi_max"] >= P.a_phi


def _summary(argv: list[str], tmp: Path) -> tuple[dict, str]:
    assert stability_cli.main([*argv, "--ts-sweep", "0.01", "0.05", "--no-validation",
                    "--out", str(tmp)]) == 0
    data = json.loads((tmp / "stability.json").read_text())
    return data, (tmp / "report.md").read_text()


def test_report_text_follows_the_numbers_at_ts_005(tmp_path: Path) -> None:
    data, report = _summary(["--ts", "0.05"], tmp_path)
    assert data["ti_crit_discrete_s"] is None and not data["paper_ti"]["discrete"]["stable"]
    summary = report.split("## 1.")[0]
    assert "no Ti stabilises the loop at this T_s" in summary
    assert "At the paper's Ti = 0.5 s: unstable" in summary and "stable but thin" not in summary
    assert "Validation:** not run" in summary and data["validation_engine"] is None
    for bad in (r"no Ti s\b", r"\?", r"none s\b", "stable but thin", "limit cycle"):
        assert not re.search(bad, report.replace("not a clean limit cycle", "")), bad
    assert "No Ti stabilises the loop at this T_s" in report.split("## 7.")[1]


def test_report_text_follows_the_numbers_with_small_a_phi(tmp_path: Path) -> None:
    data, report = _summary(["--set", "ttc.a_phi=2"], tmp_path)
    h = data["heading_loop"]
    assert h["discrete"]["stable"] and data["validation_a_phi"] == 2.0
    summary = report.split("## 1.")[0]
    assert "a_phi = 2 it is **linearly stable at every T_s**" in summary
    assert "saturation keeps the heading bounded" not in summary
    assert "stable but thin" in summary  # PM 8.6 deg < 30 deg, the numbers of the paper's Ti
    assert "?" not in report and "none s" not in report


@pytest.mark.parametrize("argv, word", [
    (["--ti", "-0.5"], "--ti"),
    (["--ts", "0"], "--ts"),
    (["--set", "ttc.nope=1"], "nope"),
    (["--set", "foo.Kp=1"], "foo"),
    (["--set", "ttc.Kp=abc"], "Kp"),
    (["--engine", "warp"], "warp"),
])
def test_bad_input_exits_2_with_one_line(argv: list[str], word: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert stability_cli.main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and word in err
    assert not (tmp_path / "o").exists()
