"""The direct simulator (testbench.direct) and `python -m testbench.run --engine direct`:
the paper's runs without collision, the avoiding action off collides, determinism by
seed, summary.json, and the metrics recomputed here from the recording."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from testbench.experiments.metrics import compute_metrics
from testbench.loop.direct import simulate
from testbench.loop.system import build_system
from testbench.scenarios.loader import load_scenario

B = 0.15


def _cli(*args: str, cwd) -> subprocess.CompletedProcess:
    """`python -m testbench.run --engine direct ARGS` in a fresh interpreter (no figures if the
    CLI can skip them: they are not what these tests check)."""
    from testbench.run import _parser

    quick = [a for a in ("--no-figures",)
             if any(a in act.option_strings for act in _parser()._actions)]
    return subprocess.run([sys.executable, "-m", "testbench.run", "--engine", "direct", *quick,
                           *args], cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def runs():
    """Each (scenario, controller, settings, seed) simulated once per module."""
    cache = {}

    def get(scenario, controller, settings=None, seed=None):
        key = (scenario, controller, tuple(sorted((settings or {}).items())), seed)
        if key not in cache:
            sc = load_scenario(scenario)
            system = build_system(sc, controller, seed, settings)
            cache[key] = (sc, system, simulate(system))
        return cache[key]

    return get


def clearance(rec, obstacles) -> np.ndarray:
    """Gap between the robot's circular body and the nearest obstacle surface, per t_k."""
    t = rec.t
    x, y = rec["plant.x"], rec["plant.y"]
    gaps = np.full(len(t), np.inf)
    for o in obstacles:
        cx, cy = o.x + o.vx * t, o.y + o.vy * t
        gaps = np.minimum(gaps, np.sqrt((x - cx) ** 2 + (y - cy) ** 2) - o.r - B)
    return gaps


def mse_cm2(rec) -> float:
    ex = rec["vv.x_ref"] - rec["plant.x"]
    ey = rec["vv.y_ref"] - rec["plant.y"]
    return float(np.sum((ex * ex + ey * ey) * 1.0e4) / len(rec.t))


KNOWN_PI_II = pytest.mark.xfail(
    strict=True, reason="known (docs/results.md): the PI's saturated heading term drowns the "
    "OAC's correction, so the PI hits the moved obstacles of Scenario II")


@pytest.mark.parametrize(("scenario", "controller"), [
    ("I", "pi"), ("I", "flc"), ("II", "flc"), pytest.param("II", "pi", marks=KNOWN_PI_II)])
def test_no_collision(runs, scenario, controller):
    sc, _, rec = runs(scenario, controller)
    gap = clearance(rec, sc.obstacles)
    assert np.min(gap) > 0.0, f"collision at t = {rec.t[np.argmin(gap)]:.2f} s"
    m = compute_metrics(rec, sc.obstacles, B)
    assert not m.collision
    assert m.min_clearance_m == pytest.approx(np.min(gap), abs=1e-12)


def test_scenario_II_without_avoiding_action_collides(runs):
    sc, system, rec = runs("II", "flc", {"cc.K2_max": "0"})
    assert system.component("cc").params.K2_max == 0.0
    assert np.min(clearance(rec, sc.obstacles)) < 0.0
    assert compute_metrics(rec, sc.obstacles, B).collision
    # and without the avoiding action the OAC's output never reaches the wheels
    _, _, with_oac = runs("II", "flc")
    assert not np.array_equal(rec["plant.x"], with_oac["plant.x"])


@pytest.mark.parametrize(("scenario", "controller"), [("I", "pi"), ("II", "flc")])
def test_metrics_recomputed_from_the_recording(runs, scenario, controller):
    sc, _, rec = runs(scenario, controller)
    m = compute_metrics(rec, sc.obstacles, B)
    mine = mse_cm2(rec)
    assert m.mse_cm2 == pytest.approx(mine, rel=1e-12)
    assert m.rmse_cm == pytest.approx(math.sqrt(mine), rel=1e-12)
    err = [math.hypot(a - c, b - d) * 100.0 for a, b, c, d in
           zip(rec["vv.x_ref"], rec["vv.y_ref"], rec["plant.x"], rec["plant.y"])]
    assert m.max_error_cm == pytest.approx(max(err), rel=1e-12)
    assert len(err) == sc.steps + 1  # every communication point, 0 and t_end included


def test_recording_timing_and_initial_values(runs):
    sc, _, rec = runs("I", "flc")
    n = sc.steps
    assert n == 3500 and rec.data.shape[0] == n + 1
    assert np.array_equal(rec.t, np.arange(n + 1) * sc.ts)  # t_k = k * ts, never t += ts
    # the plant outputs its initial state at t_0; the virtual vehicle starts at (2, 4.5)
    assert (rec["plant.x"][0], rec["plant.y"][0]) == (1.85, 4.3)
    assert rec["plant.phi"][0] == pytest.approx(-0.75 * math.pi, abs=1e-15)
    assert (rec["vv.x_ref"][0], rec["vv.y_ref"][0]) == pytest.approx((2.0, 4.5), abs=1e-12)
    # after T_travel the virtual vehicle rests at the goal (4.5, 0.5)
    after = rec.t >= sc.T_travel
    assert np.allclose(rec["vv.x_ref"][after], 4.5, atol=1e-12)
    assert np.allclose(rec["vv.y_ref"][after], 0.5, atol=1e-12)
    # the filter starts at rest and the saturation holds the wheels within 15 rad/s
    assert rec["filter.wL_f"][0] == 0.0 and rec["filter.wD_f"][0] == 0.0
    assert np.max(np.abs(rec["sat.wL_s"])) <= 15.0 and np.max(np.abs(rec["sat.wD_s"])) <= 15.0


def test_same_seed_bit_identical_different_seed_different(runs):
    _, system, a = runs("II", "flc")
    b = simulate(system)
    assert np.array_equal(a.t, b.t) and a.names == b.names
    assert np.array_equal(a.data, b.data)
    _, _, c = runs("II", "flc", seed=2)
    assert not np.array_equal(a["plant.x_meas"], c["plant.x_meas"])
    assert not np.array_equal(a["plant.x"], c["plant.x"])  # noise feeds back into the path


def _hand_loop(system, n_steps: int) -> dict[str, list[float]]:
    """A second, hand-wired implementation of DESIGN.md section 1: at each t_k the blocks'
    outputs in signal-flow order, then every block steps with the inputs of t_k."""
    blk = {c.name: c.make_block() for c in system.components}
    ts = system.scenario.ts
    pi = system.controller == "pi"
    log = {k: [] for k in ("x", "y", "wL", "wD", "d_obs")}
    for k in range(n_steps + 1):
        t = k * ts
        x_ref, y_ref, phi_ref, vx_ref, vy_ref, _ = blk["vv"].outputs(t, ())
        x, y, phi, xm, ym, phim = blk["plant"].outputs(t, ())
        u_ttc = ((x_ref, y_ref, phi_ref, vx_ref, vy_ref, xm, ym, phim) if pi
                 else (x_ref, y_ref, phi_ref, xm, ym, phim))
        wlt, wdt = blk["ttc"].outputs(t, u_ttc)
        d_obs, bearing = blk["sensor"].outputs(t, (x, y, phi))
        (dw,) = blk["oac"].outputs(t, (d_obs, bearing))
        wl, wd = blk["cc"].outputs(t, (wlt, wdt, dw, d_obs))
        wlf, wdf = blk["filter"].outputs(t, (wl, wd))
        wls, wds = blk["sat"].outputs(t, (wlf, wdf))
        for name, v in zip(log, (x, y, wls, wds, d_obs)):
            log[name].append(v)
        if k == n_steps:
            break
        blk["vv"].step(t, ts, ())
        blk["ttc"].step(t, ts, u_ttc)
        blk["sensor"].step(t, ts, (x, y, phi))
        blk["oac"].step(t, ts, (d_obs, bearing))
        blk["cc"].step(t, ts, (wlt, wdt, dw, d_obs))
        blk["filter"].step(t, ts, (wl, wd))
        blk["sat"].step(t, ts, (wlf, wdf))
        blk["plant"].step(t, ts, (wls, wds))
    return log


@pytest.mark.parametrize("controller", ["pi", "flc"])
def test_direct_simulator_equals_a_hand_wired_loop(controller):
    sc = dataclasses.replace(load_scenario("II"), t_end=6.0)
    system = build_system(sc, controller)
    rec = simulate(system)
    log = _hand_loop(system, sc.steps)
    for name, col in (("x", "plant.x"), ("y", "plant.y"), ("wL", "sat.wL_s"),
                      ("wD", "sat.wD_s"), ("d_obs", "sensor.d_obs")):
        assert np.array_equal(np.array(log[name]), rec[col]), name


CONTRACT_FIELDS = {"scenario", "controller", "seed", "ts", "steps", "mse_cm2", "rmse_cm",
                   "max_error_cm", "min_clearance_m", "collision", "wall_s"}


def test_cli_writes_summary_with_every_contract_field(tmp_path):
    out = tmp_path / "res"
    p = _cli("--scenario", "I", "--controller", "all", "--seed", "4", "--out", str(out),
             cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [(r["scenario"], r["controller"]) for r in summary] == [
        ("I", "pi"), ("I", "flc"), ("I", "kanayama")]
    for r in summary:
        assert CONTRACT_FIELDS <= set(r), CONTRACT_FIELDS - set(r)
        assert r["verdict"] == "pass"
        assert (r["seed"], r["ts"], r["steps"]) == (4, 0.01, 3500)
        assert r["collision"] is False and r["min_clearance_m"] > 0.0
        assert isinstance(r["wall_s"], float) and r["wall_s"] > 0.0
        assert r["rmse_cm"] == pytest.approx(math.sqrt(r["mse_cm2"]), rel=1e-12)
        # the time series written beside it gives the same MSE, computed here
        (csv,) = sorted((out / "timeseries").glob(f"*I_{r['controller']}*.csv"))
        header = csv.read_text().split("\n", 1)[0].split(",")
        data = np.loadtxt(csv, delimiter=",", skiprows=1)
        col = {name: data[:, i] for i, name in enumerate(header)}
        assert len(data) == 3501 and col["time"][-1] == pytest.approx(35.0)
        e2 = ((col["vv.x_ref"] - col["plant.x"]) ** 2
              + (col["vv.y_ref"] - col["plant.y"]) ** 2) * 1.0e4
        assert r["mse_cm2"] == pytest.approx(float(np.mean(e2)), rel=1e-9)
        assert r["max_error_cm"] == pytest.approx(float(np.sqrt(e2.max())), rel=1e-9)


def test_cli_run_with_collision_fails_the_verdict(tmp_path):
    out = tmp_path / "res"
    p = _cli("--scenario", "II", "--controller", "flc", "--set", "cc.K2_max=0",
             "--out", str(out), cwd=tmp_path)
    assert p.returncode == 1, p.stderr
    (r,) = json.loads((out / "summary.json").read_text())
    assert r["collision"] is True and r["min_clearance_m"] < 0.0 and r["verdict"] == "fail"
    rate = next(g for g in r["guards"] if g["name"] == "max_collision_rate")
    assert not rate["passed"] and rate["bound"] == 0.04
    assert r["claims"] == []  # the paper claims nothing about a run without the OAC


def test_cli_same_seed_same_bytes(tmp_path):
    files = []
    for name in ("a", "b"):
        out = tmp_path / name
        p = _cli("--scenario", "I", "--controller", "pi", "--out", str(out), cwd=tmp_path)
        assert p.returncode == 0, p.stderr
        series = sorted((out / "timeseries").glob("*.csv"))
        assert series
        files.append({p.name: p.read_bytes() for p in series})
        summary = json.loads((out / "summary.json").read_text())
        files[-1]["summary"] = [{k: v for k, v in r.items() if k != "wall_s"} for r in summary]
    assert files[0] == files[1]
