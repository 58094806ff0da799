"""The single-FMU exports (python -m testbench.export, fmu-manipulation-toolbox containers):
valid FMUs whose closed loop equals our fmpy master's Jacobi run under fmpy.simulate_fmu,
libcosim and the C host, and whose controller with our DiffDrive FMU equals it too."""

from __future__ import annotations

import functools
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from tests.fmu_support import built_fmus

pytest.importorskip("fmu_manipulation_toolbox")

CASES = [("I", "pi"), ("I", "flc"), ("II", "pi"), ("II", "flc")]
POSE = ("x", "y", "phi")
TOL = 1e-9


@functools.lru_cache(maxsize=1)
def _fmu_dir() -> Path:
    from fmus.build import build_all

    fmus = built_fmus()
    out = next(iter(fmus.values())).parent
    build_all(out, ["Monitor"], verbose=False)
    return out


@functools.cache
def _case(scenario: str, controller: str):
    """(system, exported FMUs, our fmpy master's Jacobi recording) of one case."""
    from testbench.export.containers import export
    from testbench.loop.engines import RunOptions, run_system
    from testbench.loop.system import build_system
    from testbench.scenarios.loader import load_scenario

    system = build_system(load_scenario(scenario), controller)
    out = Path(tempfile.mkdtemp(prefix=f"robot_containers_{scenario}_{controller}_"))
    done = export(system, _fmu_dir(), out)
    rec = run_system(system, RunOptions(algorithm="jacobi", fmu_dir=_fmu_dir()))
    return system, done, rec


def _mse_cm2(x, y, system, rec) -> float:
    return float(np.mean((100.0 * np.hypot(rec["vv.x_ref"] - x, rec["vv.y_ref"] - y)) ** 2))


def _assert_pose(got: dict, system, rec, rows=slice(None)) -> None:
    for p in POSE:
        np.testing.assert_allclose(got[p], rec[f"plant.{p}"][rows], rtol=0, atol=TOL, err_msg=p)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES[:1] + CASES[3:], ids=lambda c: "-".join(c))
def test_both_fmus_validate_with_units_descriptions_and_default_experiment(case):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    system, done, _ = _case(*case)
    for fmu in (done.controller, done.closed_loop):
        assert validate_fmu(str(fmu)) == []
        md = read_model_description(str(fmu))
        exp = md.defaultExperiment
        assert (float(exp.stopTime), float(exp.stepSize)) == (system.scenario.t_end,
                                                              system.scenario.ts)
        exposed = [v for v in md.modelVariables if v.causality in ("input", "output")]
        assert exposed and all(v.unit and v.description for v in exposed), fmu.name
    md = read_model_description(str(done.closed_loop))
    assert [v.name for v in md.modelVariables if v.causality == "input"] == []
    assert {v.name for v in md.modelVariables if v.causality == "output"} == {
        "x", "y", "phi", "x_ref", "y_ref", "phi_ref", "error", "clearance"}


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(c))
def test_closed_loop_fmu_under_fmpy_simulate_is_our_jacobi_master(case):
    from fmpy import extract, simulate_fmu

    from testbench.experiments.metrics import clearance_m, compute_metrics, tracking_error_m

    system, done, rec = _case(*case)
    sc = system.scenario
    # extracted into a folder that outlives the call: the FMUs' bundled modules stay
    # imported in this process and must keep finding their data files
    res = simulate_fmu(extract(str(done.closed_loop)), output_interval=sc.ts)
    assert len(res) == sc.steps + 1
    _assert_pose(res, system, rec)
    b = system.component("plant").params.b
    np.testing.assert_allclose(res["error"], tracking_error_m(rec), rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["clearance"], clearance_m(rec, sc.obstacles, b),
                               rtol=0, atol=1e-12)
    ours = compute_metrics(rec, sc.obstacles, b)
    assert math.isclose(float(np.mean((100.0 * res["error"]) ** 2)), ours.mse_cm2,
                        rel_tol=1e-12)
    assert math.isclose(_mse_cm2(res["x"], res["y"], system, rec), ours.mse_cm2, rel_tol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(c))
def test_closed_loop_fmu_under_libcosim_is_our_jacobi_master(case):
    from testbench.cosim.libcosim_engine import run_libcosim

    system, done, rec = _case(*case)
    sc = system.scenario
    _, values = run_libcosim({"robot": str(done.closed_loop)}, {}, [], sc.ts, sc.steps,
                             [("robot", p) for p in POSE])
    _assert_pose({p: values[("robot", p)] for p in POSE}, system, rec)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(c))
def test_closed_loop_fmu_in_the_c_host_is_our_jacobi_master(case, tmp_path):
    from fmpy import read_model_description

    from tests.c_host.host import run_c_host

    system, done, rec = _case(*case)
    sc = system.scenario
    md = read_model_description(str(done.closed_loop))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    rows = np.array(run_c_host(done.closed_loop, md.coSimulation.modelIdentifier, sc.ts,
                               sc.steps, {}, [vrs[p] for p in POSE], workdir=tmp_path,
                               timeout=300, extra_pythonpath=[str(Path(__file__).parents[1])],
                               no_free=True))
    assert rows.shape == (sc.steps, 4)  # t_1 .. t_N
    _assert_pose({p: rows[:, i + 1] for i, p in enumerate(POSE)}, system, rec, slice(1, None))
    assert math.isclose(_mse_cm2(np.r_[rec["plant.x"][0], rows[:, 1]],
                                 np.r_[rec["plant.y"][0], rows[:, 2]], system, rec),
                        _mse_cm2(rec["plant.x"], rec["plant.y"], system, rec), rel_tol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(c))
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_controller_fmu_with_our_diffdrive_fmu_is_the_same_loop(case, algorithm):
    from testbench.cosim.execute import run_structure
    from testbench.cosim.ssd import read_system_structure

    system, done, rec = _case(*case)
    got = run_structure(read_system_structure(done.controller_plant_ssd), "fmpy", algorithm)
    _assert_pose({p: got[f"plant.{p}"] for p in POSE}, system, rec)
    np.testing.assert_allclose(got["controller.x_ref"], rec["vv.x_ref"], rtol=0, atol=TOL)


def test_monitor_block_is_the_metrics_of_the_testbench():
    """The Monitor's equations against testbench/experiments/metrics.py, off the origin and
    with moving obstacles (each term can fail)."""
    from plant.monitor import Monitor, MonitorParams
    from testbench.cosim.recording import Recording
    from testbench.experiments.metrics import clearance_m, tracking_error_m
    from testbench.scenarios.loader import Obstacle

    obstacles = [Obstacle(2.0, 3.0, 0.2, 0.05, -0.02), Obstacle(3.5, 1.0, 0.3, 0.0, 0.0)]
    mon = Monitor(MonitorParams(obstacles="2.0,3.0,0.2,0.05,-0.02;3.5 1.0 0.3 0 0", b=0.15))
    t = np.linspace(0.0, 20.0, 201)
    x, y = 2.0 + np.cos(0.3 * t), 2.0 + 1.5 * np.sin(0.2 * t)
    xr, yr = x + 0.1 * np.sin(t), y - 0.05 * np.cos(0.7 * t)
    rec = Recording(t, ["plant.x", "plant.y", "vv.x_ref", "vv.y_ref"],
                    np.column_stack([x, y, xr, yr]))
    got = np.array([mon.outputs(float(tk), [a, b, c, d]) for tk, a, b, c, d in
                    zip(t, x, y, xr, yr)])
    np.testing.assert_allclose(got[:, 0], tracking_error_m(rec), rtol=0, atol=1e-15)
    np.testing.assert_allclose(got[:, 1], clearance_m(rec, obstacles, 0.15), rtol=0, atol=1e-14)
    assert Monitor().outputs(0.0, [0.0, 0.0, 3.0, 4.0]) == (5.0, 1.0e6)


def test_monitor_fmu_is_its_block():
    """Monitor.fmu replays its own reference pair (the block called directly) to 1e-12."""
    from fmpy.validation import validate_fmu

    from tests.fmu_support import Driven

    fmu = _fmu_dir() / "Monitor.fmu"
    assert validate_fmu(str(fmu)) == []
    import csv
    import zipfile

    with zipfile.ZipFile(fmu) as z:
        names = [n for n in z.namelist() if n.startswith("documentation/") and n.endswith(".csv")]
        tables = {n: list(csv.reader(z.read(n).decode().splitlines())) for n in names}
    inputs = next(v for k, v in tables.items() if "in" in Path(k).stem.lower())
    ref = next(v for k, v in tables.items() if "ref" in Path(k).stem.lower())
    t = np.array([float(r[0]) for r in inputs[1:]])
    u = np.array([[float(v) for v in r[1:]] for r in inputs[1:]])
    want = np.array([[float(v) for v in r[1:]] for r in ref[1:]])
    drv = Driven(fmu)
    try:
        np.testing.assert_allclose(drv.run(t, u), want, rtol=0, atol=1e-12)
    finally:
        drv.free()


def test_string_start_values_must_have_no_blanks():
    from fmus.container import start_text
    from testbench.export.containers import compact_rows

    assert compact_rows("2.0 4.5; 3.0, 4.0 ;4.5 0.5") == "2.0,4.5;3.0,4.0;4.5,0.5"
    assert start_text("vv.T_travel", 0.1) == "0.1" and start_text("p.seed", 3) == "3"
    with pytest.raises(ValueError, match="vv.waypoints"):
        start_text("vv.waypoints", "2.0 4.5; 4.5 0.5")
