"""Every block as an FMI 3.0 co-simulation FMU (pythonfmu3, fmus/fmi3/) and the FMI 3.0
master (testbench/cosim/fmi3/master3.py): valid, the same interface as the FMI 2.0 FMU,
bit-identical runs, FMU state round trips."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from testbench.cosim import pythonfmu_exit
from testbench.cosim.fmi3.master3 import Fmi3Master
from testbench.cosim.master import FmpyMaster
from testbench.cosim.ssd import FMU_TYPE, read_system_structure
from testbench.loop.direct import simulate
from testbench.loop.engines import RunOptions, run_system
from testbench.loop.ssp_export import write_ssd, write_ssp
from testbench.loop.system import build_system
from testbench.scenarios.loader import load_scenario

from .fmu_support import built_fmus, built_fmus3


@pytest.fixture(scope="module")
def fmus3():
    return built_fmus3()


@pytest.fixture(scope="module")
def fmus2():
    return built_fmus()


def _fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def test_every_fmi3_fmu_validates(fmus3):
    assert len(fmus3) >= 9
    for name, fmu in fmus3.items():
        assert validate_fmu(str(fmu)) == [], name
        assert read_model_description(str(fmu)).fmiVersion == "3.0"
        with zipfile.ZipFile(fmu) as z:  # pythonfmu3's sources/ lack buildDescription.xml
            assert not any(n.startswith("sources/") for n in z.namelist()), name


_SAME = ("causality", "variability", "initial", "unit", "description", "min", "max")
_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


def _start(v):
    return None if v.start is None else str(v.start).lower()


def test_fmi3_fmus_have_the_fmi2_variables_and_dependencies(fmus2, fmus3):
    for name, fmu in fmus3.items():
        md3, md2 = read_model_description(str(fmu)), read_model_description(str(fmus2[name]))
        v3 = {v.name: v for v in md3.modelVariables if v.causality != "independent"}
        v2 = {v.name: v for v in md2.modelVariables}
        assert list(v3) == list(v2), name
        for n, a in v2.items():
            b = v3[n]
            assert _TYPE[a.type] == b.type, (name, n)
            assert [getattr(a, k) for k in _SAME] == [getattr(b, k) for k in _SAME], (name, n)
            assert _start(a) == _start(b), (name, n)
        deps = {md.fmiVersion: {u.variable.name: [d.name for d in u.dependencies]
                                for u in md.outputs} for md in (md2, md3)}
        assert deps["2.0"] == deps["3.0"], name
        cs2, cs3 = md2.coSimulation, md3.coSimulation
        assert cs3.canGetAndSetFMUstate and cs3.canSerializeFMUstate, name
        assert cs2.canHandleVariableCommunicationStepSize == \
            cs3.canHandleVariableCommunicationStepSize, name
        time_var = [v for v in md3.modelVariables if v.causality == "independent"]
        assert [(v.name, v.unit) for v in time_var] == [("time", "s")], name


def _structure(system, fmus, tmp_path, name):
    return read_system_structure(write_ssd(system, _fmu_dir(fmus), tmp_path / name))


@pytest.mark.parametrize("scenario", ["I", "II"])
@pytest.mark.parametrize("controller", ["pi", "flc"])
def test_fmi3_run_is_bit_identical_to_fmi2_and_direct(fmus2, fmus3, tmp_path, scenario,
                                                      controller):
    system = build_system(load_scenario(scenario), controller)
    fmi3 = Fmi3Master(_structure(system, fmus3, tmp_path, "s3.ssd")).run()
    fmi2 = FmpyMaster(_structure(system, fmus2, tmp_path, "s2.ssd")).run()
    ref = simulate(system)
    assert fmi3.names == fmi2.names and sorted(fmi3.names) == sorted(ref.names)
    np.testing.assert_array_equal(fmi3.t, ref.t)
    for name in ref.names:
        np.testing.assert_array_equal(fmi3[name], fmi2[name], err_msg=name)
        np.testing.assert_array_equal(fmi3[name], ref[name], err_msg=name)


def test_fmi3_jacobi_is_bit_identical_to_fmi2_jacobi(fmus2, fmus3, tmp_path):
    system = build_system(dataclasses.replace(load_scenario("II"), t_end=5.0), "flc")
    fmi3 = Fmi3Master(_structure(system, fmus3, tmp_path, "j3.ssd"), "jacobi").run()
    fmi2 = FmpyMaster(_structure(system, fmus2, tmp_path, "j2.ssd"), "jacobi").run()
    gs = Fmi3Master(_structure(system, fmus3, tmp_path, "g3.ssd")).run()
    for name in fmi2.names:
        np.testing.assert_array_equal(fmi3[name], fmi2[name], err_msg=name)
    assert np.max(np.abs(gs["plant.x"] - fmi3["plant.x"])) > 1e-6


def test_run_system_with_fmi3_option_and_the_ssd_it_writes(fmus3, tmp_path):
    system = build_system(dataclasses.replace(load_scenario("I"), t_end=1.0), "pi")
    opts = RunOptions(fmu_dir=_fmu_dir(fmus3), ssd_dir=tmp_path, fmi=3)
    rec = run_system(system, opts)
    np.testing.assert_array_equal(rec["plant.x"], simulate(system)["plant.x"])
    ssd = next(tmp_path.glob("*.ssd"))
    comps = [e for e in ET.parse(ssd).iter() if e.tag.endswith("}Component")]
    # SSP 1.0 has one FMU type for every FMI version
    assert comps and all(c.get("type") == FMU_TYPE for c in comps)
    assert all("test-fmus3/" in c.get("source") for c in comps)
    from fmpy.ssp.ssd import read_ssd  # fmpy's own SSP reader accepts it (schema checked)

    archive = write_ssp(system, _fmu_dir(fmus3), tmp_path / "I_pi3.ssp")
    read_ssd(str(archive), validate=True)
    again = Fmi3Master(read_system_structure(archive)).run()
    np.testing.assert_array_equal(again["plant.x"], rec["plant.x"])


def _inputs(md, rng, n):
    names = [v.name for v in md.modelVariables if v.causality == "input"]
    return names, rng.uniform(-1.0, 1.0, size=(n, len(names)))


def _drive(fmu, vr_in, vr_out, u, t0, h):
    out = []
    for k, row in enumerate(u):
        if len(vr_in):
            fmu.setFloat64(vr_in, list(row))
        out.append(fmu.getFloat64(vr_out))
        fmu.doStep(t0 + k * h, h)
    return np.array(out)


@pytest.mark.parametrize("model", ["VirtualVehicle", "PiTtc", "FuzzyTtc", "KanayamaTtc",
                                   "ObstacleSensor", "Oac", "Combiner", "OutputFilter",
                                   "Saturation", "DiffDrive"])
def test_fmu_state_round_trip_gives_the_same_outputs(fmus3, model):
    from fmpy import extract
    from fmpy.fmi3 import FMU3Slave

    fmu_path = fmus3[model]
    md = read_model_description(str(fmu_path))
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="rt")
    fmu.instantiate()
    pythonfmu_exit.guard_loaded()
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    names, u = _inputs(md, np.random.default_rng(3), 60)
    var = {v.name: v for v in md.modelVariables}
    vr_in = [var[n].valueReference for n in names]
    vr_out = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    h = 0.01
    _drive(fmu, vr_in, vr_out, u[:20], 0.0, h)
    state = fmu.getFMUState()
    blob = fmu.serializeFMUState(state)
    first = _drive(fmu, vr_in, vr_out, u[20:], 20 * h, h)
    fmu.setFMUState(state)
    again = _drive(fmu, vr_in, vr_out, u[20:], 20 * h, h)
    fmu.setFMUState(fmu.deserializeFMUState(blob))
    thrice = _drive(fmu, vr_in, vr_out, u[20:], 20 * h, h)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, thrice)
    if model == "DiffDrive":  # the noise generator is part of the state
        assert np.std(np.diff(first[:, 3])) > 0
    fmu.freeFMUState(state)
    fmu.terminate()
    fmu.fmi3FreeInstance(fmu.component)
