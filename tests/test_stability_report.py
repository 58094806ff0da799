"""The stability report rendered from the real linear analysis (no closed-loop runs) and a
few hand-made validation rows: numbers land formatted in their section, verdicts follow the
flags in the data, a missing value is an error. The byte-for-byte comparison with the
former f-string report was made once, at the move to the template (issue 8)."""

from __future__ import annotations

import copy
import math

import pytest
from jinja2 import UndefinedError

from testbench.analysis import stability as st
from testbench.analysis import stability_model as sm
from testbench.report.render import fmt, oneline
from testbench.report.stability_findings import agreement, margin_verdict
from testbench.report.stability_report import plot_margins, report_text


@pytest.fixture(scope="module")
def linear() -> dict:
    data, _ = st.analyse(sm.LoopParams(), [0.2, 0.5, 1.0], [0.01, 0.02, 0.05], {},
                         validate=False, ts_validate=[0.01, 0.05])
    return data


@pytest.fixture
def data(linear: dict) -> dict:
    return copy.deepcopy(linear)


def _section(report: str, title: str) -> str:
    """From the heading that starts with `title` to the next heading of its level."""
    part = report.split(f"## {title}", 1)[1]
    return part.split("\n## ", 1)[0]


def _run(ti: float, pred: bool, obs: bool, near: bool = False) -> dict:
    return {"ti_s": ti, "predicted_stable": pred, "observed_stable": obs,
            "within_10pct_of_crit": near, "rms_error_window_m": 0.05 if obs else 20.0,
            "saturated_window_fraction": 0.5, "rmse_m": 0.04}


def _ts_run(ts: float, pred: bool, obs: bool) -> dict:
    return {"ts_s": ts, "ti_crit_discrete_s": 0.3, "ti_over_crit": 1.5,
            "within_10pct_of_crit": False, "predicted_stable": pred, "observed_stable": obs,
            "observed_stable_noisy": [obs, not obs]}


def test_critical_ti_appears_formatted_in_each_section(data: dict) -> None:
    data["ti_crit_discrete_s"] = 0.123456
    report = report_text(data, {})
    assert "stable iff Ti > 0.1235 s." in _section(report, "Summary")
    assert "discrete as implemented 0.12346 s," in _section(report, "2.")
    assert "critical value (0.123 s at T_s = 0.01 s)" in _section(report, "7.")
    # the swept rows of section 2, one per Ti, radius to 5 digits
    rows = [r for r in _section(report, "2.").splitlines() if r.startswith("| 0.5 |")]
    assert rows == [f"| 0.5 | stable | {data['margins'][1]['max_pole_radius']:.5f} | "
                    + rows[0].split(" | ", 3)[3]]

    data["ti_crit_discrete_s"] = None  # no Ti stabilises the sampled loop
    report = report_text(data, {})
    assert "no Ti stabilises the loop at this T_s." in _section(report, "Summary")
    assert "discrete as implemented none (no Ti stabilises it)" in _section(report, "2.")
    assert "- **No Ti stabilises the loop at this T_s** (0.01 s" in _section(report, "7.")


def test_verdict_words_follow_the_stability_flags(data: dict) -> None:
    pd = data["paper_ti"]["discrete"]
    assert margin_verdict(pd) == "thin"  # the paper's Ti: PM 8.6 deg < 30
    assert "deg: stable but thin." in _section(report_text(data, {}), "Summary")
    pd["stable"] = False
    assert "deg: unstable." in _section(report_text(data, {}), "Summary")
    pd.update(stable=True, gain_margin_db=None, phase_margin_deg=45.0)
    assert "stable with comfortable margins at T_s" in _section(report_text(data, {}), "7.")

    heading = "**linearly unstable at every T_s**"
    report = report_text(data, {})
    assert heading in report and "- The heading gain a_phi/T_s of eq. 4" in report
    data["heading_loop"]["discrete"]["stable"] = True
    report = report_text(data, {})
    assert heading not in report and "**linearly stable at every T_s**" in report
    assert "- The heading gain a_phi/T_s of eq. 4" not in report


def test_validation_rows_counted_and_explained(data: dict) -> None:
    assert "- **Validation:** not run (--no-validation)." in report_text(data, {})
    rows = [_run(0.1, False, False), _run(0.26, False, True, near=True),
            _run(0.4, True, False), _run(1.0, True, True)]
    facts = agreement(rows, "ti_s")
    assert facts["n"] == 3 and [b["x"] for b in facts["bad"]] == [0.4]
    assert facts["pred_stable"] and not facts["pred_unstable"]
    data.update(validation=rows, validation_ts=[_ts_run(0.01, True, True)],
                validation_engine="direct")
    report = report_text(data, {})
    summary = _section(report, "Summary")
    assert ("Over Ti: they **disagree for 1 of 3** values further than 10 % from the critical "
            "Ti: Ti = 0.4 s (predicted stable, observed unstable).") in summary
    assert "Over T_s at Ti = 0.5 s: prediction and observation agree for all 1 values" in summary
    table = _section(report, "6.")
    assert "| 0.4 | 1.45 | stable | unstable | 20 | 0.50 | **no** |" in table
    assert "| 0.26 | 0.94 | unstable | stable | 0.05 | 0.50 | no (within 10 %) |" in table
    assert "| 0.01 | 0.300 | 1.50 | stable | stable | S, U | yes |" in table
    assert "Predicted stable, observed unstable: the along-path loop" in table
    assert "Predicted unstable, observed stable" not in table
    # section 5: unstable at 0.4, stable above: the bracket is 0.4 to 1 s, above Ti_crit
    assert ("turns unstable between Ti = 0.4 and 1 s, above the predicted 0.277 s"
            in _section(report, "5."))


def test_a_missing_value_is_an_error(data: dict) -> None:
    del data["params"]["a_v"]  # read by the template only
    with pytest.raises(UndefinedError, match="a_v"):
        report_text(data, {})


def test_a_missing_row_value_is_an_error(data: dict) -> None:
    del data["margins"][0]["max_pole_radius"]
    with pytest.raises(UndefinedError, match="max_pole_radius"):
        report_text(data, {})


def test_figures_linked_only_when_written(data: dict) -> None:
    assert "![" not in report_text(data, {})
    report = report_text(data, {"pole_map": "pole_map.png", "ti_crit_vs_ts": "t.png"})
    assert "![closed-loop poles over Ti](pole_map.png)" in _section(report, "2.")
    assert "![critical Ti versus T_s](t.png)" in _section(report, "3.")


def test_filters() -> None:
    assert fmt(0.27676, ".3f") == "0.277" and fmt(9.335) == "9.335"
    assert fmt(None, ".2f", "-") == "-" and fmt(math.nan, ".2f", "none") == "none"
    assert fmt(math.nan, ".2f") == "nan"
    with pytest.raises(TypeError):
        fmt(None, ".2f")  # without a placeholder a missing number is an error
    assert oneline("- a\n  b {x}\n\n  c.\n") == "- a b {x} c.\n" and oneline(" \n") == ""


def test_plot_on_given_axes(data: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2)
    try:
        assert plot_margins(data, ax=ax) is fig
        assert len(ax[1].lines) >= 2  # discrete and continuous phase margins
    finally:
        plt.close(fig)
