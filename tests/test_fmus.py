"""The nine FMUs: valid, self-describing, conformant, equal to their block classes."""

from __future__ import annotations

import dataclasses
import io
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fmus.build import block_class
from fmus.catalogue import BY_NAME, FMUS
from fmus.reference import reference_outputs, scripted_inputs, time_grid

from .fmu_support import Driven, built_fmus

NAMES = [s.model_name for s in FMUS]


@pytest.fixture(scope="module")
def fmus() -> dict[str, Path]:
    return built_fmus()


@pytest.mark.parametrize("name", NAMES)
def test_validate_fmu_has_no_findings(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_model_structure_states_exact_feedthrough(fmus, name):
    cls = block_class(BY_NAME[name])
    md = read_model_description(str(fmus[name]))
    declared = {out: set(deps) for out, _, _, deps in cls.OUTPUTS}
    found = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert found == declared
    initial = {u.variable.name for u in md.initialUnknowns}
    assert initial == set(declared)
    for u in md.initialUnknowns:  # feedthrough inputs plus every (exact) parameter
        params = {v.name for v in md.modelVariables if v.causality == "parameter"}
        assert {d.name for d in u.dependencies} == declared[u.variable.name] | params


@pytest.mark.parametrize("name", NAMES)
def test_every_variable_has_description_unit_and_causality(fmus, name):
    cls = block_class(BY_NAME[name])
    md = read_model_description(str(fmus[name]))
    units = {n: u for n, u, *_ in (*cls.INPUTS, *cls.OUTPUTS)}
    units |= {f.name: f.metadata["unit"] for f in dataclasses.fields(cls.Params)}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real" and units[v.name] != "1":
            assert v.unit == units[v.name], v.name
        if v.causality == "parameter":
            assert v.variability in ("fixed", "tunable") and v.initial == "exact"
        if v.causality == "input":
            assert v.start is not None
    assert float(md.defaultExperiment.stepSize) == 0.01


@pytest.mark.parametrize("name", NAMES)
def test_shipped_reference_pair_replays_to_1e12(fmus, name):
    with zipfile.ZipFile(fmus[name]) as z:
        u_csv = np.loadtxt(io.BytesIO(z.read(f"documentation/{name}_in.csv")), delimiter=",",
                           skiprows=1, ndmin=2)
        ref = np.loadtxt(io.BytesIO(z.read(f"documentation/{name}_ref.csv")), delimiter=",",
                         skiprows=1, ndmin=2)
    d = Driven(fmus[name])
    y = d.run(u_csv[:, 0], u_csv[:, 1:])
    d.free()
    np.testing.assert_allclose(y, ref[:, 1:], rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_fmu_equals_block_called_directly(fmus, name):
    """Independent of the shipped pair: fresh scripted inputs, the block itself."""
    cls = block_class(BY_NAME[name])
    t = time_grid()[:60]
    u = scripted_inputs(cls, t + 0.123)
    d = Driven(fmus[name])
    y = d.run(t, u)
    d.free()
    np.testing.assert_allclose(y, reference_outputs(cls, t, u), rtol=0, atol=1e-12)


def test_fmpy_simulate_runs_each_fmu_on_its_default_experiment(fmus):
    from fmpy import simulate_fmu

    for name in NAMES:
        result = simulate_fmu(str(fmus[name]))
        assert result["time"][-1] == pytest.approx(1.0)


def test_two_instances_keep_independent_state(fmus):
    a = Driven(fmus["OutputFilter"], "a")
    b = Driven(fmus["OutputFilter"], "b")
    for k in range(10):
        a.set_inputs([1.0, -1.0])
        b.set_inputs([5.0, 0.0])
        a.fmu.doStep(k * 0.01, 0.01)
        b.fmu.doStep(k * 0.01, 0.01)
    alpha = 1.0 - np.exp(-0.1 / 0.2)  # ten steps of 0.01 s, exact first-order response
    assert a.get_outputs() == pytest.approx([alpha, -alpha], abs=1e-12)
    assert b.get_outputs() == pytest.approx([5 * alpha, 0.0], abs=1e-12)
    a.free()
    b.free()


@pytest.mark.parametrize("name", NAMES)
def test_reset_gives_the_outputs_of_a_fresh_instance(fmus, name):
    t = time_grid()[:30]
    cls = block_class(BY_NAME[name])
    u = scripted_inputs(cls, t)
    d = Driven(fmus[name])
    first = d.run(t, u)
    d.fmu.reset()
    d.fmu.setupExperiment(startTime=0.0)
    d.fmu.enterInitializationMode()
    d.fmu.exitInitializationMode()
    again = d.run(t, u)
    d.free()
    np.testing.assert_array_equal(first, again)


def test_tunable_parameter_changes_between_steps(fmus):
    d = Driven(fmus["Combiner"])
    assert d.vars["K2_max"].variability == "tunable"
    d.set_inputs([1.0, 2.0, 10.0, 0.0])  # at contact: K1 = K1_min, K2 = K2_max
    assert d.get_outputs() == pytest.approx([0.4 * 1 - 0.6 * 10, 0.4 * 2 + 0.6 * 10])
    d.fmu.doStep(0.0, 0.01)
    d.set("K2_max", 0.0)
    assert d.get_outputs() == pytest.approx([0.4, 0.8])
    d.fmu.doStep(0.01, 0.01)
    d.free()


def test_fixed_parameter_after_initialisation_is_refused(fmus):
    d = Driven(fmus["Saturation"], logging=True)
    d.set("w_max", 3.0)  # fixed: logged as an error, not applied
    with pytest.raises(FMICallException) as exc:
        d.fmu.doStep(0.0, 0.01)
    assert exc.value.status == 2  # fmi2Discard
    d.free()


def test_parameter_out_of_range_is_reported_not_fatal(fmus, capfd):
    d = Driven(fmus["Saturation"], params={"w_max": -1.0}, logging=True)
    with pytest.raises(FMICallException) as exc:
        d.fmu.doStep(0.0, 0.01)
    assert exc.value.status == 2
    d.free()
    out = capfd.readouterr().out
    assert "w_max" in out and "-1.0" in out


def test_nan_input_is_reported_with_its_name(fmus, capfd):
    d = Driven(fmus["OutputFilter"], logging=True)
    d.set_inputs([float("nan"), 0.0])
    with pytest.raises(FMICallException) as exc:
        d.fmu.doStep(0.0, 0.01)
    assert exc.value.status == 2
    d.free()
    assert "input wL = nan" in capfd.readouterr().out


def test_exception_in_step_is_reported_as_discard(fmus, capfd):
    d = Driven(fmus["PiTtc"], params={"T_s": 0.02}, logging=True)
    with pytest.raises(FMICallException) as exc:
        d.fmu.doStep(0.0, 0.01)  # eq. 4 needs the step to equal T_s
    assert exc.value.status == 2
    d.free()
    assert "differs from PiParams.T_s" in capfd.readouterr().out


@pytest.mark.parametrize("name", NAMES)
def test_fmu_state_save_step_restore_step_is_bit_identical(fmus, name):
    md = read_model_description(str(fmus[name]))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    cls = block_class(BY_NAME[name])
    t = time_grid()
    u = scripted_inputs(cls, t)
    d = Driven(fmus[name])
    d.run(t[:20], u[:20])  # 19 steps
    state = d.fmu.getFMUstate()
    blob = d.fmu.serializeFMUstate(state)

    def tail() -> np.ndarray:
        rows = []
        for k in range(19, 40):
            d.set_inputs(u[k])
            rows.append(d.get_outputs())
            d.fmu.doStep(float(t[k]), 0.01)
        return np.array(rows)

    first = tail()
    d.fmu.setFMUstate(state)
    second = tail()
    d.fmu.setFMUstate(d.fmu.deSerializeFMUstate(blob))
    third = tail()
    d.fmu.freeFMUstate(state)
    d.free()
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(first, third)


def test_nine_fmus_in_one_process_run_their_own_block(fmus):
    driven = {n: Driven(fmus[n], f"{n}_inst") for n in NAMES}
    t = time_grid()[:10]
    for name, d in driven.items():
        cls = block_class(BY_NAME[name])
        u = scripted_inputs(cls, t)
        np.testing.assert_allclose(d.run(t, u), reference_outputs(cls, t, u), atol=1e-12)
    bundles = {m.split(".")[0] for m in sys.modules if m.startswith("robotfmu_")}
    assert {f"robotfmu_{n.lower()}" for n in NAMES} <= bundles
    for d in driven.values():
        d.free()


ISOLATED = r"""
import importlib.abc, sys
blocked = {"controllers", "plant", "fmus", "testbench", *sys.argv[3].split(",")} - {""}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in blocked:
            raise ImportError(f"{name} must not be needed here")
sys.meta_path.insert(0, Block())
try:
    import controllers  # noqa: F401
    raise SystemExit("project still importable")
except ImportError:
    pass
from fmpy import simulate_fmu
r = simulate_fmu(sys.argv[1], stop_time=0.5)
print(repr(float(r[sys.argv[2]][-1])))
"""


@pytest.mark.parametrize("name", NAMES)
def test_fmu_copied_to_an_empty_folder_runs_without_the_project(fmus, tmp_path, name):
    """A separate interpreter where neither this project nor any third-party package that
    the FMU does not declare can be imported (numpy stays: fmpy itself needs it)."""
    import shutil

    copy = tmp_path / f"{name}.fmu"
    shutil.copy2(fmus[name], copy)
    with zipfile.ZipFile(copy) as z:
        declared = z.read("resources/requirements.txt").decode().split()
    blocked = ",".join(sorted({"scipy"} - set(declared)))
    output = block_class(BY_NAME[name]).OUTPUTS[0][0]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    res = subprocess.run([sys.executable, "-c", ISOLATED, str(copy), output, blocked],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    if name == "DiffDrive":  # wheels at rest: the robot stays at its start x0 = 1.85 m
        assert float(res.stdout.strip().splitlines()[-1]) == 1.85


def test_requirements_list_exactly_the_third_party_imports(fmus):
    expected = {"VirtualVehicle": ["numpy", "scipy"], "DiffDrive": ["numpy"]}
    for name in NAMES:
        with zipfile.ZipFile(fmus[name]) as z:
            declared = z.read("resources/requirements.txt").decode().split()
            bundled = [n for n in z.namelist() if n.endswith(".py") and "/robotfmu_" in n]
        assert declared == expected.get(name, []), name
        module = BY_NAME[name].module.split(".")[1]
        assert any(n.endswith(f"/{module}.py") for n in bundled)
        assert not any(n.endswith("/virtual_vehicle.py") for n in bundled) or \
            name == "VirtualVehicle"


def test_c_host_runs_plant_and_controller(fmus, tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "fmu_c_host", Path(__file__).parent / "c_host" / "host.py")
    host = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(host)
    # DiffDrive: both wheels 10 rad/s -> straight line at r * 10 = 0.6 m/s along phi0
    md = read_model_description(str(fmus["DiffDrive"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    rows = host.run_c_host(fmus["DiffDrive"], "DiffDrive", 0.01, 50,
                           {vr["wL"]: 10.0, vr["wD"]: 10.0}, [vr["x"], vr["y"]],
                           workdir=tmp_path / "plant")
    phi0 = -3 * np.pi / 4
    assert rows[-1][1] == pytest.approx(1.85 + 0.6 * 0.5 * np.cos(phi0), abs=1e-12)
    assert rows[-1][2] == pytest.approx(4.3 + 0.6 * 0.5 * np.sin(phi0), abs=1e-12)
    # Combiner at a gap of d_c / 2: K1 = 0.7, K2 = 0.3 (eq. 8 by hand)
    md = read_model_description(str(fmus["Combiner"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    rows = host.run_c_host(fmus["Combiner"], "Combiner", 0.01, 3,
                           {vr["wLt"]: 10.0, vr["wDt"]: 12.0, vr["dw"]: 5.0, vr["d_obs"]: 0.225},
                           [vr["wL"], vr["wD"]], workdir=tmp_path / "cc")
    assert rows[-1][1:] == pytest.approx([0.7 * 10 - 0.3 * 5, 0.7 * 12 + 0.3 * 5], abs=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_every_output_is_readable_right_after_initialisation(fmus, name):
    d = Driven(fmus[name])
    values = d.get_outputs()  # before any input is set or step taken
    d.free()
    assert len(values) == len(block_class(BY_NAME[name]).OUTPUTS)
    assert all(np.isfinite(values)), values
