"""Claims and guards of `python -m testbench.run` on hand-made runs: the rules of
docs/readings.md, a collision never a PASS, intervals by hand."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from testbench.experiments import verdicts as V


def _runs(rmses, collisions=None):
    collisions = collisions or [False] * len(rmses)
    return [{"seed": i + 1, "rmse_cm": r, "mse_cm2": r * r, "collision": c}
            for i, (r, c) in enumerate(zip(rmses, collisions))]


def test_no_collision_claim_is_reproduced_only_without_a_collision():
    c = V.collision_claim("II", "pi", _runs([10.0, 11.0], [False, True]), oac_on=True)
    assert c.id == "C4" and c.verdict == V.NOT_REPRODUCED
    assert c.evidence.startswith("1 of 2 seeds collide, rate 0.50")
    assert V.collision_claim("III", "flc", _runs([9.0]), True).verdict == V.REPRODUCED
    assert V.collision_claim("III", "flc", _runs([9.0]), True).id == "C7"
    # without the OAC (cc.K2_max = 0) the paper claims nothing about collisions
    assert V.collision_claim("II", "pi", _runs([10.0], [True]), oac_on=False) is None


def test_cross_claims_pair_by_seed():
    groups = {("I", "pi"): _runs([10.0, 12.0, 11.0]), ("I", "flc"): _runs([18.0, 19.0, 18.5])}
    c1 = V.cross_claims(groups)[0]
    # differences 8, 7, 7.5: mean 7.5, s = 0.5, t(0.975, 2) = 4.3027 -> [6.258, 8.742]
    assert c1.id == "C1" and c1.verdict == V.NOT_REPRODUCED
    assert "+7.50 cm [+6.26, +8.74] over 3 paired seeds" in c1.evidence
    one = V.cross_claims({("II", "pi"): _runs([20.0]), ("II", "flc"): _runs([15.0])})[0]
    assert one.verdict == V.REPRODUCED and "1 seed: no interval" in one.evidence


@dataclass(frozen=True)
class Acc:
    max_mean_mse_cm2: float | None = None
    max_mean_rmse_cm: float | None = None
    max_collision_rate: float | None = None


def test_guards_bound_the_mean_and_the_collision_rate():
    g = {x.name: x for x in V.guards(_runs([10.0, 14.0]), Acc(max_mean_rmse_cm=12.0))}
    assert g["max_mean_rmse_cm"].value == 12.0 and g["max_mean_rmse_cm"].passed
    g = V.guards(_runs([10.0, 14.1]), Acc(max_mean_rmse_cm=12.0))[0]
    assert not g.passed
    # one collision in one seed: Wilson lower end 1/(1 + z^2) = 0.2065 > 0.1 -> FAIL
    rate = V.guards(_runs([10.0], [True]), Acc(max_collision_rate=0.1))[0]
    assert not rate.passed and rate.value == 1.0
    z2 = 1.959963984540054 ** 2
    assert float(rate.evidence.split("[")[1].split(",")[0]) == pytest.approx(1 / (1 + z2),
                                                                             abs=5e-3)
    # no collision in one seed passes a zero bound's lower-end test (lower end 0)
    assert V.guards(_runs([10.0]), Acc(max_collision_rate=0.0))[0].passed


def test_run_scenario_ii_pi_reports_c4_not_reproduced_and_exits_0(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, "-m", "testbench.run", "--engine", "direct",
                          "--scenario", "II", "--controller", "pi", "--no-figures", "--out",
                          str(tmp_path)], cwd=root, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr  # a claim that fails is a finding, not an error
    assert "claim C4 with the OAC no collision (Scenario II, PI): NOT REPRODUCED" in res.stdout
    (rec,) = json.loads((tmp_path / "summary.json").read_text())
    assert rec["collision"] and rec["verdict"] == "pass"
    assert [c["verdict"] for c in rec["claims"]] == ["NOT REPRODUCED"]
    # a guard that fails still exits 1
    res = subprocess.run([sys.executable, "-m", "testbench.run", "--engine", "direct",
                          "--scenario", "II", "--controller", "pi", "--set", "pi.Kp=0",
                          "--no-figures", "--out", str(tmp_path / "g")], cwd=root,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 1 and "guard max_mean_rmse_cm <= 17.3: FAIL" in res.stdout
