"""The study: claims decided by the declared rules on hand-made rows, the product stage's
choice of readings, and `python -m testbench.study --quick` end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from testbench.study import claims as C
from testbench.study.outputs import fmu_check, product_readings
from testbench.study.plan import ALTERNATIVES, CELLS, DEFAULT, StudyPlan

ROOT = Path(__file__).resolve().parents[1]


def _row(reading, cell, seed, rmse=10.0, collision=False, u_noise=1.0, engine="direct"):
    return {"reading": reading, "cell": cell, "seed": seed, "engine": engine, "status": "ok",
            "error": None, "rmse_cm": rmse, "mse_cm2": rmse ** 2, "mae_cm": rmse * 0.8,
            "collision": collision, "u_noise_rad_s": u_noise, "max_error_cm": 2 * rmse,
            "min_clearance_m": 0.1, "saturated_share": 0.0}


def test_paired_difference_decides_by_its_interval():
    # FLC better than PI by exactly 1 cm on every seed but one: interval below 0 -> holds
    rows = [_row("D", "I/pi", s, 10.0 + 0.1 * s) for s in range(1, 11)]
    rows += [_row("D", "I/flc", s, 9.0 + 0.1 * s + (0.05 if s == 3 else 0)) for s in range(1, 11)]
    v = {x.claim: x for x in C.decide(C.Rows(rows, "D"))}
    assert v["C1"].verdict == C.HOLDS and "n = 10" in v["C1"].evidence
    # the other way round: fails; equal on average with noise: undecided
    flipped = [{**r, "cell": {"I/pi": "I/flc", "I/flc": "I/pi"}[r["cell"]]} for r in rows]
    assert C.decide(C.Rows(flipped, "D"))[0].verdict == C.FAILS
    noisy = [_row("D", "I/pi", s, 10.0) for s in range(1, 5)]
    noisy += [_row("D", "I/flc", s, 10.0 + (-1) ** s) for s in range(1, 5)]
    assert C.decide(C.Rows(noisy, "D"))[0].verdict == C.UNDECIDED
    assert v["C6"].verdict == C.NO_DATA


def test_collision_claims():
    cells = ["I/pi", "I/flc", "II/pi", "II/flc"]
    rows = [_row("D", c, s) for c in cells for s in range(1, 6)]
    assert C.decide(C.Rows(rows, "D"))[3].verdict == C.HOLDS
    rows[7] = {**rows[7], "collision": True}  # one run of twenty collides
    c4 = C.decide(C.Rows(rows, "D"))[3]
    assert c4.verdict == C.FAILS and c4.evidence.startswith("1/20 collide = 0.050")
    # C5: without the OAC most runs collide: 10/10 -> Wilson low 0.72 > 1/2
    no_oac = [_row("D", c, s, collision=True) for c in ("II/pi/noOAC", "II/flc/noOAC")
              for s in range(1, 11)]
    assert C.decide(C.Rows(no_oac, "D"))[4].verdict == C.HOLDS
    few = [_row("D", c, s, collision=True) for c in ("II/pi/noOAC", "II/flc/noOAC")
           for s in range(1, 3)]
    assert C.decide(C.Rows(few, "D"))[4].verdict == C.UNDECIDED  # 2/2: Wilson low 0.34


def test_other_readings_rows_and_fmu_rows_are_not_mixed_in():
    rows = [_row("D", "I/pi", 1, 10.0), _row("R1a", "I/pi", 1, 99.0),
            _row("D", "I/pi", 1, 55.0, engine="fmpy")]
    assert C.Rows(rows, "D").mean("I/pi", "rmse_cm") == 10.0


def test_fmu_check_compares_every_metric():
    a = _row("D", "I/pi", 1)
    rows = [a, {**a, "engine": "fmpy"}, _row("D", "II/pi", 1),
            {**_row("D", "II/pi", 1), "engine": "fmpy", "rmse_cm": 10.000000001}]
    out = fmu_check(rows)
    assert (out["checked"], out["equal"]) == (2, 1) and "II/pi" in out["mismatches"][0]


def test_product_takes_the_switches_that_move_a_claim():
    def rows_for(reading, flc_better):
        return ([_row(reading, "I/pi", s, 10.0 + 0.1 * s) for s in range(1, 6)]
                + [_row(reading, "I/flc", s, (9.0 if flc_better else 11.0) + 0.1 * s)
                   for s in range(1, 6)])
    movers = {"R1a", "R3b", "R6a"}
    rows = rows_for("D", False)
    for r in ALTERNATIVES:
        rows += rows_for(r.id, r.id in movers)
    points = product_readings(rows, (DEFAULT, *ALTERNATIVES), cap=16)
    # R1, R3b and R6 move C1: their product without the single points = 4 combinations
    assert sorted(p.id for p in points) == sorted(
        ["R1a+R3b", "R1a+R6a", "R3b+R6a", "R1a+R3b+R6a"])
    assert dict(next(p for p in points if p.id == "R1a+R6a").settings) == {
        "pi.dphi_time_s": 0.2, "flc.distance_scale": 0.5}
    assert len(product_readings(rows, (DEFAULT, *ALTERNATIVES), cap=1)) == 1


def test_plan_runs_every_cell_and_seed_once_plus_the_fmu_check():
    plan = StudyPlan(Path("x"), (DEFAULT, ALTERNATIVES[0]), CELLS[:3], (1, 2, 3))
    runs = list(plan.runs())
    assert len(runs) == plan.size() == 2 * 3 * 4
    assert len({r.run_id for r in runs}) == len(runs)
    assert [r.engine for r in runs[:4]] == ["direct"] * 3 + ["fmpy"]
    r1a = [r for r in runs if dict(r.axes)["reading"] == "R1a"][0]
    assert dict(r1a.settings) == {"pi.dphi_time_s": 0.2}


@pytest.mark.slow
def test_quick_study_end_to_end(tmp_path):
    res = subprocess.run([sys.executable, "-m", "testbench.study", "--quick", "--seeds", "3",
                          "--jobs", "2", "--out", str(tmp_path / "s")], cwd=ROOT,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "s" / "claims.json").read_text())
    assert data["fmu_check"]["checked"] == 3 * 6 and not data["fmu_check"]["mismatches"]
    assert set(data["matrix"]) == {"D", "R1b", "R3b"}
    assert all(v["verdict"] in (C.HOLDS, C.FAILS, C.UNDECIDED, C.NO_DATA)
               for m in data["matrix"].values() for v in m.values())
    text = (tmp_path / "s" / "claims.md").read_text()
    assert "--quick" in text and "| C4 with the OAC" in text
    assert (tmp_path / "s" / "figures" / "claims_matrix.png").stat().st_size > 0
