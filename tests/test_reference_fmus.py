"""The FMI Reference FMUs (../shared/reference-fmus, FMUs nobody here wrote) under our fmpy
master and libcosim: each alone at its default experiment, systems of them over every FMI
2.0 type (tests/ssd/), a connection between mismatched types refused. Every FMU message is
logged, and none may be a warning or an error.

Expected values are derived by hand from the Reference FMUs' sources (in each FMU's
sources/): Dahlquist integrates x' = -k x with forward Euler at its FIXED_SOLVER_STEP 0.1 s
(cosimulation.c doFixedStep: x += 0.1 * (-k x)); Stair's counter starts at 1 and its time
events at every whole second add 1 (model.c eventUpdate), and at 10 it ends the
simulation (fmi2DoStep returns fmi2Discard, fmi2Terminated true); Feedthrough's every
output is its input of the same type (model.c calculateValues).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from testbench.cosim.master import FmpyMaster, StructureError
from testbench.cosim.recording import Recording
from testbench.cosim.ssd import read_system_structure

from .fmu_support import ROOT

REF = ROOT.parent / "shared" / "reference-fmus"
SSD = Path(__file__).parent / "ssd"
pytestmark = pytest.mark.skipif(not (REF / "fmi2").is_dir(),
                                reason=f"the FMI Reference FMUs are not in {REF}")

# The default experiment's stepSize; where it has none, the grid of data/<Model>_out.csv
# (Resource, 1 s) or the FMU's own FIXED_SOLVER_STEP (Feedthrough, 0.1 s).
DEFAULT_EXPERIMENT = {  # model: (stop time, step)
    "BouncingBall": (3.0, 0.01), "Dahlquist": (10.0, 0.1), "Stair": (10.0, 0.2),
    "Resource": (1.0, 1.0), "VanDerPol": (20.0, 0.01), "Feedthrough": (2.0, 0.1)}
CS_RESULTS = ("BouncingBall", "Dahlquist", "Stair", "Resource")  # data/*_out.csv is CS
BAD = re.compile(r"warning|error|fatal|discard", re.IGNORECASE)


def _no_bad_log(master: FmpyMaster) -> None:
    """No FMU logged a message of status or category warning or error."""
    bad = [(name, *rec) for name, recs in master.fmu_log.items() for rec in recs
           if BAD.search(rec[0]) or BAD.search(rec[1])]
    assert bad == []


def _single_ssd(folder: Path, model: str) -> Path:
    stop, step = DEFAULT_EXPERIMENT[model]
    path = folder / f"{model}.ssd"
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" \
xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" version="1.0" name="{model}">
  <ssd:System name="alone">
    <ssd:Elements>
      <ssd:Component name="{model.lower()}" type="application/x-fmu-sharedlibrary" \
source="{(REF / 'fmi2' / f'{model}.fmu').as_posix()}"/>
    </ssd:Elements>
    <ssd:Annotations>
      <ssc:Annotation type="org.robot-fmu-stack.master"><FixedStepMaster stepSize="{step!r}"/>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="{stop!r}"/>
</ssd:SystemStructureDescription>
""")
    return path


def _alone(tmp_path: Path, model: str) -> tuple[FmpyMaster, Recording]:
    master = FmpyMaster(read_system_structure(_single_ssd(tmp_path, model)))
    rec = master.run()
    _no_bad_log(master)
    return master, rec


def _fmpy(model: str) -> np.ndarray:
    from fmpy import simulate_fmu

    logs = []
    res = simulate_fmu(str(REF / "fmi2" / f"{model}.fmu"), fmi_type="CoSimulation",
                       output_interval=DEFAULT_EXPERIMENT[model][1],
                       logger=lambda *a: logs.append(a))
    assert not [a for a in logs if a[2] != 0]  # fmpy's own run: no message above OK
    return res


@pytest.mark.parametrize("model", CS_RESULTS)
def test_alone_equals_the_reference_result_exactly(tmp_path, model):
    from fmpy.util import read_csv

    ref = read_csv(str(REF / "data" / f"{model}_out.csv"))
    theirs = _fmpy(model)
    ours_master, ours = _alone(tmp_path, model)
    for res in (theirs, ours):
        np.testing.assert_array_equal(res["time"] if res is theirs else res.t, ref["time"])
    for name in ref.dtype.names[1:]:
        np.testing.assert_array_equal(theirs[name], ref[name], err_msg=name)
        np.testing.assert_array_equal(ours[f"{model.lower()}.{name}"], ref[name], err_msg=name)
    if model == "Stair":  # it ended the simulation at 9 s, where counter reached 10
        assert ours_master.terminated == ("stair", 9.0) and len(ours.t) == 46
        assert ours["stair.counter"].dtype == np.int64 and ours["stair.counter"][-1] == 10
    else:
        assert ours_master.terminated is None


@pytest.mark.parametrize("model", ["VanDerPol", "Feedthrough"])
def test_alone_equals_fmpy_simulate_fmu(tmp_path, model):
    theirs = _fmpy(model)
    _, ours = _alone(tmp_path, model)
    np.testing.assert_array_equal(ours.t, theirs["time"])
    for name in theirs.dtype.names[1:]:
        column = ours[f"{model.lower()}.{name}"]
        np.testing.assert_array_equal(column, theirs[name], err_msg=name)
        assert (column.dtype.kind, theirs[name].dtype.kind) in (
            ("f", "f"), ("i", "i"), ("b", "b")), name
    if model == "Feedthrough":  # fmpy records no Strings: the start value, by hand
        assert list(ours["feedthrough.String_output"]) == ["Set me!"] * 21
        assert list(ours["feedthrough.Enumeration_output"]) == [1] * 21


def _dahlquist(k: float, n: int) -> np.ndarray:
    """Forward Euler with step 0.1 as Dahlquist's doFixedStep computes it."""
    x = [1.0]
    for _ in range(n):
        x.append(x[-1] + 0.1 * (-k * x[-1]))
    return np.array(x)


def _delayed(values: np.ndarray, links: int) -> np.ndarray:
    """What arrives `links` Jacobi links later: one step per link, t_0 consistent."""
    return np.concatenate([np.repeat(values[:1], links), values[:len(values) - links]])


def _expected(ssd: str, algorithm: str) -> dict[str, np.ndarray]:
    jacobi = algorithm != "gauss-seidel"
    if ssd == "dahlquist_feedthrough":
        x = _dahlquist(0.5, 30)  # k = 0.5 from the SSD, a fixed parameter
        np.testing.assert_allclose(x, 0.95 ** np.arange(31), rtol=1e-13)  # closed form
        return {"dq.x": x, "ft.Float64_continuous_output": _delayed(x, 1) if jacobi else x,
                "ft.Int32_output": np.zeros(31, dtype=int)}
    if ssd == "stair_feedthrough":
        counter = 1 + np.arange(26) // 5  # + 1 at every whole second, h = 0.2 s
        return {"stair.counter": counter,
                "ft.Int32_output": _delayed(counter, 1) if jacobi else counter}
    x = _dahlquist(1.0, 10)
    np.testing.assert_allclose(x, 0.9 ** np.arange(11), rtol=1e-13)
    out = {"dq.x": x, "ft1.Float64_continuous_output": _delayed(x, 1) if jacobi else x,
           "ft2.Float64_continuous_output": _delayed(x, 2) if jacobi else x}
    for ft in ("ft1", "ft2"):  # ft1's start values, ft2 through the connections
        out |= {f"{ft}.Int32_output": np.full(11, -7), f"{ft}.Boolean_output": np.full(11, True),
                f"{ft}.String_output": np.array(['say "hi"'] * 11, dtype=object)}
    return out


SYSTEMS = ("dahlquist_feedthrough", "stair_feedthrough", "boolean_string")


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("ssd", SYSTEMS)
def test_systems_of_reference_fmus_under_the_fmpy_master(ssd, algorithm):
    master = FmpyMaster(read_system_structure(SSD / f"{ssd}.ssd"), algorithm)
    rec = master.run()
    _no_bad_log(master)
    for name, want in _expected(ssd, algorithm).items():
        got = rec[name]
        assert got.dtype.kind == np.asarray(want).dtype.kind, name  # its own type
        np.testing.assert_array_equal(got, want, err_msg=name)
    if ssd == "boolean_string":  # Enumeration: ft1's start value by item name; ft2 its own
        assert list(rec["ft1.Enumeration_output"]) == [1] * 11
        assert list(rec["ft2.Enumeration_output"]) == [1] * 11


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "testbench.run", *args],
                          capture_output=True, text=True, cwd=ROOT)


def _fmu_log_lines(res: subprocess.CompletedProcess) -> list[str]:
    """libcosim's lines for FMU messages: "[FMI status=..., category=...] message"."""
    return [line for line in (res.stdout + res.stderr).splitlines() if "[FMI status=" in line]


@pytest.mark.parametrize("ssd", SYSTEMS)
def test_the_same_systems_under_libcosim(ssd, tmp_path):
    res = _cli("--ssd", str(SSD / f"{ssd}.ssd"), "--engine", "libcosim", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert [line for line in _fmu_log_lines(res) if BAD.search(line)] == []
    rec = Recording.read_csv(tmp_path / f"{ssd}.csv")
    for name, want in _expected(ssd, "jacobi").items():  # libcosim is Jacobi
        np.testing.assert_array_equal(rec[name], np.asarray(want, dtype=rec[name].dtype),
                                      err_msg=name)


def test_csv_carries_each_type(tmp_path):
    """Integer as a whole number, Boolean as 0/1, String quoted (a quote doubled)."""
    res = _cli("--ssd", str(SSD / "boolean_string.ssd"), "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    lines = (tmp_path / "boolean_string.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:4] == ["time", "dq.x", "ft1.Float64_continuous_output",
                          "ft1.Float64_discrete_output"]
    row = dict(zip(header, lines[2].split(",")))
    assert row["dq.x"] == "0.90000000000000002" and row["ft1.Int32_output"] == "-7"
    assert row["ft2.Boolean_output"] == "1" and row["ft1.Enumeration_output"] == "1"
    assert row["ft2.String_output"] == '"say ""hi"""'
    back = Recording.read_csv(tmp_path / "boolean_string.csv")
    assert list(back["ft2.String_output"]) == ['say "hi"'] * 11
    np.testing.assert_array_equal(back["dq.x"], _dahlquist(1.0, 10))


def _edited(tmp_path: Path, ssd: str, old: str, new: str) -> Path:
    text = (SSD / f"{ssd}.ssd").read_text()
    assert old in text
    path = tmp_path / f"{ssd}_edited.ssd"
    path.write_text(text.replace(old, new).replace('source="../../../shared/',
                                                   f'source="{REF.parent.as_posix()}/'))
    return path


@pytest.mark.parametrize("engine", ["fmpy", "libcosim"])
def test_a_connection_between_mismatched_types_is_exit_2_naming_both_ends(tmp_path, engine):
    p = _edited(tmp_path, "stair_feedthrough", 'endConnector="Int32_input"',
                'endConnector="Float64_continuous_input"')
    res = _cli("--ssd", str(p), "--engine", engine, "--out", str(tmp_path))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.splitlines() == [
        "error: connection stair.counter -> ft.Float64_continuous_input: type mismatch: "
        "stair.counter is Integer, ft.Float64_continuous_input is Real"]


def test_a_connector_type_the_fmu_does_not_have_is_refused(tmp_path):
    p = _edited(tmp_path, "stair_feedthrough",
                '<ssd:Connector name="Int32_input" kind="input"><ssc:Integer/>',
                '<ssd:Connector name="Int32_input" kind="input"><ssc:Real/>')
    with pytest.raises(StructureError, match="component 'ft': connector 'Int32_input' is "
                                             "declared Real in the SSD, the FMU's variable "
                                             "is Integer"):
        FmpyMaster(read_system_structure(p))


def test_enumeration_by_item_name_and_connected(tmp_path):
    """fmpy master: an Enumeration start value by item name and an Enumeration connection;
    an item the type lacks is refused, and libcosim (which ignores Enumerations) says so."""
    p = _edited(tmp_path, "boolean_string",
                '<ssv:Parameter name="Int32_input">',
                '<ssv:Parameter name="Enumeration_input"><ssv:Enumeration value="Option 2"/>'
                '</ssv:Parameter><ssv:Parameter name="Int32_input">')
    text = p.read_text().replace("</ssd:Connections>", '<ssd:Connection startElement="ft1" '
                                 'startConnector="Enumeration_output" endElement="ft2" '
                                 'endConnector="Enumeration_input"/></ssd:Connections>')
    p.write_text(text)
    master = FmpyMaster(read_system_structure(p), "jacobi")
    rec = master.run()
    _no_bad_log(master)
    assert rec["ft2.Enumeration_output"].dtype == np.int64
    assert list(rec["ft1.Enumeration_output"]) == list(rec["ft2.Enumeration_output"]) == [2] * 11
    res = _cli("--ssd", str(p), "--engine", "libcosim", "--out", str(tmp_path))
    assert res.returncode == 2 and "libcosim 0.11 ignores FMI 2.0 Enumeration" in res.stderr
    p.write_text(text.replace('value="Option 2"', 'value="Option 3"'))
    with pytest.raises(StructureError, match=r"'Option 3' is not an item of Option "
                                             r"\(Option 1 = 1, Option 2 = 2\)"):
        FmpyMaster(read_system_structure(p))
