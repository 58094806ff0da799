"""The fmpy master against the direct oracle, libcosim, and bad system structures."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmus.bundle import PYTHONFMU_KEEPALIVE
from testbench.cosim.graph import AlgebraicLoopError
from testbench.cosim.master import FmpyMaster, MasterError, StructureError
from testbench.cosim.ssd import read_system_structure
from testbench.loop.direct import simulate
from testbench.loop.engines import RunOptions, run_libcosim_structure
from testbench.loop.ssp_export import write_ssd, write_ssp
from testbench.loop.system import build_system
from testbench.scenarios.loader import load_scenario

from .fmu_support import ROOT, TEST_FMU_DIR, built_fmus


@pytest.fixture(scope="module")
def fmu_dir() -> Path:
    built_fmus()
    return TEST_FMU_DIR


def _structure(system, fmu_dir, tmp_path, name="s.ssd"):
    return read_system_structure(write_ssd(system, fmu_dir, tmp_path / name))


@pytest.mark.parametrize("scenario", ["I", "II", "III"])
@pytest.mark.parametrize("controller", ["pi", "flc"])
def test_gauss_seidel_reproduces_direct_bit_for_bit(fmu_dir, tmp_path, scenario, controller):
    system = build_system(load_scenario(scenario), controller)
    fmi = FmpyMaster(_structure(system, fmu_dir, tmp_path)).run()
    ref = simulate(system)
    assert sorted(fmi.names) == sorted(ref.names)
    np.testing.assert_array_equal(fmi.t, ref.t)
    for name in ref.names:
        np.testing.assert_array_equal(fmi[name], ref[name], err_msg=name)


@pytest.mark.parametrize("controller", ["pi", "flc"])
def test_jacobi_master_agrees_with_libcosim(fmu_dir, tmp_path, controller):
    sc = dataclasses.replace(load_scenario("II"), t_end=10.0)
    structure = _structure(build_system(sc, controller), fmu_dir, tmp_path)
    ours = FmpyMaster(structure, "jacobi").run()
    theirs = run_libcosim_structure(structure)
    assert sorted(ours.names) == sorted(theirs.names)
    for name in ours.names:
        np.testing.assert_allclose(ours[name], theirs[name], rtol=0, atol=1e-9, err_msg=name)
    # ... and Jacobi is a different algorithm: it does not reproduce Gauss-Seidel
    gs = FmpyMaster(structure, "gauss-seidel").run()
    assert np.max(np.abs(gs["plant.x"] - ours["plant.x"])) > 1e-6


def test_ssp_archive_runs_the_same(fmu_dir, tmp_path):
    system = build_system(dataclasses.replace(load_scenario("I"), t_end=2.0), "flc")
    archive = write_ssp(system, fmu_dir, tmp_path / "I_flc.ssp")
    rec = FmpyMaster(read_system_structure(archive)).run()
    np.testing.assert_array_equal(rec["plant.x"], simulate(system)["plant.x"])


def _edit_ssd(path: Path, old: str, new: str) -> Path:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    return path


def _system():
    return build_system(dataclasses.replace(load_scenario("I"), t_end=1.0), "pi")


def test_algebraic_loop_is_refused_naming_the_components(fmu_dir, tmp_path):
    p = write_ssd(_system(), fmu_dir, tmp_path / "loop.ssd")
    # feed the saturation's output back into the combiner: cc -> filter -> sat stays,
    # and sat.wL_s -> cc.wLt closes a loop through two feedthrough blocks
    _edit_ssd(p, 'startElement="ttc" startConnector="wLt"', 'startElement="sat" '
              'startConnector="wL_s"')
    _edit_ssd(p, 'startElement="filter" startConnector="wL_f" endElement="sat"',
              'startElement="cc" startConnector="wL" endElement="sat"')
    with pytest.raises(AlgebraicLoopError, match="cc.*sat|sat.*cc"):
        FmpyMaster(read_system_structure(p))


def test_unknown_variable_is_refused_naming_both_ends(fmu_dir, tmp_path):
    p = _edit_ssd(write_ssd(_system(), fmu_dir, tmp_path / "bad.ssd"),
                  'endElement="oac" endConnector="bearing"',
                  'endElement="oac" endConnector="bearing_deg"')
    with pytest.raises(StructureError, match=r"sensor\.bearing -> oac\.bearing_deg.*no variable"):
        FmpyMaster(read_system_structure(p))


def test_unit_mismatch_is_refused_naming_both_ends(fmu_dir, tmp_path):
    p = _edit_ssd(write_ssd(_system(), fmu_dir, tmp_path / "unit.ssd"),
                  'startElement="oac" startConnector="dw"',
                  'startElement="plant" startConnector="x"')
    with pytest.raises(StructureError, match=r"plant\.x -> cc\.dw: unit m -> rad/s"):
        FmpyMaster(read_system_structure(p))


def test_missing_fmu_is_refused(fmu_dir, tmp_path):
    p = write_ssd(_system(), tmp_path / "nowhere", tmp_path / "missing.ssd")
    with pytest.raises(StructureError, match="FMU .*VirtualVehicle.fmu not found"):
        FmpyMaster(read_system_structure(p))


FLAKY_BLOCK = '''
from dataclasses import dataclass, field


@dataclass(frozen=True)
class FlakyParams:
    w_max: float = field(default=15.0, metadata={"unit": "rad/s", "description": "limit"})
    fail_at: float = field(default=0.5, metadata={"unit": "s", "description": "failure time"})
    mode: str = field(default="clip", metadata={"unit": "1", "description": "as Saturation's"})


class FlakySaturation:
    """Saturation's ports; raises in the step that starts at fail_at."""
    INPUTS = (("wL", "rad/s", "left"), ("wD", "rad/s", "right"))
    OUTPUTS = (("wL_s", "rad/s", "left out", ("wL",)), ("wD_s", "rad/s", "right out", ("wD",)))
    Params = FlakyParams

    def __init__(self, params=None):
        self.params = params or FlakyParams()

    def reset(self):
        pass

    def outputs(self, t, u):
        m = self.params.w_max
        return (min(max(u[0], -m), m), min(max(u[1], -m), m))

    def step(self, t, dt, u):
        if t >= self.params.fail_at - 1e-9:
            raise RuntimeError("motor driver overheated")

    def get_state(self):
        return {}

    def set_state(self, state):
        pass
'''


@pytest.fixture(scope="module")
def flaky_fmu(tmp_path_factory) -> Path:
    """A Saturation look-alike built with the project's adapter that fails at t = 0.5 s."""
    src = tmp_path_factory.mktemp("flaky_src")
    pkg = src / "flakyfmu"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for name in ("adapter.py", "_blockcore.py"):
        shutil.copy2(ROOT / "fmus" / name, pkg / name)
    (pkg / "block.py").write_text(FLAKY_BLOCK)
    script = src / "flakyfmu_slave.py"
    script.write_text(
        PYTHONFMU_KEEPALIVE
        + "from flakyfmu.adapter import make_slave_base\n"
        "from flakyfmu.block import FlakySaturation as _B\n"
        "Fmi2Slave = make_slave_base(_B, model_name='Flaky', guid='flaky-1', "
        "description='fails on purpose')\n\n\n"
        "class Flaky(Fmi2Slave):\n    pass\n")
    out = tmp_path_factory.mktemp("flaky_fmu")
    # a fresh interpreter: this one runs FMUs, whose bundled pythonfmu has no binaries
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d",
                    str(out), str(pkg)], check=True, capture_output=True)
    return out / "Flaky.fmu"


def test_fmu_error_mid_run_names_fmu_time_and_log_and_keeps_partial(fmu_dir, tmp_path,
                                                                    flaky_fmu):
    shutil.copy2(flaky_fmu, tmp_path / "Flaky.fmu")
    p = write_ssd(_system(), fmu_dir, tmp_path / "flaky.ssd")
    text = p.read_text()
    text = re.sub(r'(name="sat" type="application/x-fmu-sharedlibrary" source=")[^"]+"',
                  r'\1Flaky.fmu"', text)
    p.write_text(text)
    with pytest.raises(MasterError) as exc:
        FmpyMaster(read_system_structure(p)).run()
    msg = str(exc.value)
    assert "'sat'" in msg and "t = 0.5 s" in msg and "motor driver overheated" in msg
    assert len(exc.value.partial.t) == 51  # t = 0 ... 0.5 s were recorded
    # the command line: one line on stderr, exit 1, partial CSV written
    res = subprocess.run([sys.executable, "-m", "testbench.run", "--ssd", str(p), "--out",
                          str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 1
    assert "Traceback" not in res.stderr
    assert res.stderr.splitlines()[0].startswith("error: ") and "t = 0.5 s" in res.stderr
    partial = np.loadtxt(tmp_path / "out" / "flaky_partial.csv", delimiter=",", skiprows=1)
    assert partial.shape[0] == 51


def test_fmu_without_a_binary_for_this_platform_is_refused_in_one_line(fmu_dir, tmp_path):
    """An FMU without a binary for this platform (as one built elsewhere would be)."""
    with zipfile.ZipFile(fmu_dir / "Saturation.fmu") as src, \
            zipfile.ZipFile(tmp_path / "Broken.fmu", "w") as out:
        for item in src.infolist():
            if not item.filename.startswith("binaries/linux64/"):
                out.writestr(item, src.read(item))
    p = write_ssd(_system(), fmu_dir, tmp_path / "broken.ssd")
    text = re.sub(r'(name="sat" type="application/x-fmu-sharedlibrary" source=")[^"]+"',
                  r'\1Broken.fmu"', p.read_text())
    p.write_text(text)
    needle = r"component 'sat': .*Broken.fmu has no binary for linux64 .*platforms in it: win64"
    with pytest.raises(StructureError, match=needle):
        FmpyMaster(read_system_structure(p))  # refused before anything is instantiated
    for engine in ("fmpy", "libcosim"):  # the same check before either engine runs
        res = subprocess.run([sys.executable, "-m", "testbench.run", "--ssd", str(p),
                              "--engine", engine, "--out", str(tmp_path / "out")],
                             capture_output=True, text=True, cwd=ROOT)
        assert res.returncode == 2 and "Traceback" not in res.stderr, engine  # bad input
        assert len(res.stderr.splitlines()) == 1, engine
        assert re.match("error: " + needle, res.stderr), engine


def test_fmu_whose_instantiation_fails_is_named_with_its_log(fmu_dir, tmp_path):
    """fmi2Instantiate returns NULL (the slave's constructor raises): one line, exit 1."""
    boom = b"\n\ndef _boom(self, **kw):\n    raise RuntimeError('no licence')\n\n\n" \
           b"Saturation.__init__ = _boom\n"
    with zipfile.ZipFile(fmu_dir / "Saturation.fmu") as src, \
            zipfile.ZipFile(tmp_path / "NoLicence.fmu", "w") as out:
        for item in src.infolist():
            data = src.read(item)
            out.writestr(item, data + boom if item.filename.endswith("_slave.py") else data)
    p = write_ssd(_system(), fmu_dir, tmp_path / "nolicence.ssd")
    p.write_text(re.sub(r'(name="sat" type="application/x-fmu-sharedlibrary" source=")[^"]+"',
                        r'\1NoLicence.fmu"', p.read_text()))
    needle = r"FMU 'sat' failed at instantiation: .*FMU log: .*no licence"
    # a fresh process: this one may have imported Saturation's entry module already
    res = subprocess.run([sys.executable, "-m", "testbench.run", "--ssd", str(p), "--out",
                          str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert len(res.stderr.splitlines()) == 1 and res.stderr.startswith("error: ")
    assert re.search(needle, res.stderr)


def test_options_that_do_not_fit_are_refused(fmu_dir):
    from testbench.loop.engines import check_options

    with pytest.raises(ValueError, match="libcosim runs only its own algorithm"):
        check_options(RunOptions(engine="libcosim", algorithm="gauss-seidel"))


@pytest.mark.parametrize(("old", "new", "needle"), [
    ('stepSize="0.01"', 'stepSize="0"', "stepSize '0' must be > 0"),
    ('stepSize="0.01"', 'stepSize="abc"', "stepSize 'abc' is not a number"),
    ('stepSize="0.01"', 'stepSize="-0.01"', "must be > 0"),
    ('stopTime="1.0"', 'stopTime="1.005"', "not start + a whole number"),
    ('name="sensor"', 'name="oac"', "component name 'oac' is used twice"),
])
def test_bad_experiment_or_names_in_ssd_are_refused(fmu_dir, tmp_path, old, new, needle):
    from testbench.cosim.ssd import SsdError

    p = _edit_ssd(write_ssd(_system(), fmu_dir, tmp_path / "e.ssd"), old, new)
    with pytest.raises(SsdError) as exc:
        read_system_structure(p)
    assert str(exc.value).startswith(str(p)) and needle in str(exc.value)


def test_unknown_parameter_is_refused_before_the_run(fmu_dir, tmp_path):
    p = _edit_ssd(write_ssd(_system(), fmu_dir, tmp_path / "p.ssd"),
                  '<ssv:Parameter name="K2_max">', '<ssv:Parameter name="K2max">')
    with pytest.raises(StructureError, match="component 'cc': no parameter 'K2max'"):
        FmpyMaster(read_system_structure(p))


def test_after_our_master_fmpys_own_logger_still_gets_other_instances_messages(fmu_dir,
                                                                               tmp_path,
                                                                               capfd):
    """fmpy's native logger proxy keeps one target per process; our master's logger must
    pass on the messages of instances it did not make (to fmpy's printLogMessage)."""
    import math

    from .fmu_support import Driven

    FmpyMaster(_structure(_system(), fmu_dir, tmp_path)).run()
    d = Driven(fmu_dir / "Saturation.fmu", name="someone_else", logging=True)
    d.fmu.setReal(d.vr(["wL"]), [math.nan])
    with pytest.raises(Exception, match="discard"):
        d.fmu.doStep(0.0, 0.01)
    d.free()
    assert "someone_else: input wL = nan" in capfd.readouterr().out
