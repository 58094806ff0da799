"""An FMU that cannot start on its host says why in one logged line (fmus/startup.py).

Each kind of failure runs in a fresh interpreter: without scipy (a sitecustomize.py whose
import hook refuses it, as an environment without the package would), or with an edited
copy of a built FMU (a broken bundled module, a Python it refuses, a missing file, a
constructor that raises). The hosts: fmpy (its command line as a user types it, and its
API with logging off), our master and libcosim engine (`python -m testbench.run --ssd`,
exit 2), and the C host of tests/c_host/.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fmus import startup
from fmus.bundle import MIN_PYTHON
from testbench.cosim.master import FmpyMaster, StructureError
from testbench.cosim.ssd import read_system_structure
from testbench.loop.ssp_export import write_ssd
from testbench.loop.system import build_system
from testbench.scenarios.loader import load_scenario

from .fmu_support import ROOT, Driven, built_fmus

_spec = importlib.util.spec_from_file_location("fmu_c_host_startup",
                                               Path(__file__).parent / "c_host" / "host.py")
c_host = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(c_host)

BUILT = f"{sys.version_info[0]}.{sys.version_info[1]}"
RUNNING = ".".join(map(str, sys.version_info[:3]))
FRESH = "get a fresh copy of Saturation.fmu or rebuild it: python -m fmus.build Saturation"
SAT = "robotfmu_saturation"

BLOCK_SCIPY = '''"""Test helper: this interpreter behaves as if scipy were not installed."""
import sys


class _NoScipy:
    @staticmethod
    def find_spec(name, path=None, target=None):
        if name.split(".")[0] == "scipy":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, _NoScipy)
'''

# kind -> (model, [(member ending, old text, new text or None to delete)], scipy blocked)
EDITS = {
    "missing_package": ("VirtualVehicle", [], True),
    "bundled_module": ("Saturation", [("plant/saturation.py", "class Saturation(Stateless):",
                                       "class Saturation Stateless:")], False),
    "older_python": ("Saturation", [("_slave.py", f"'requires_python': {MIN_PYTHON}",
                                     "'requires_python': (3, 99)")], False),
    "other_python": ("Saturation", [("_slave.py", f"'python': {sys.version_info[:2]}",
                                     "'python': (3, 99)"),
                                    ("plant/saturation.py", "class Saturation(Stateless):",
                                     "class Saturation Stateless:")], False),
    "damaged_resources": ("Saturation", [(f"{SAT}/adapter.py", None, None)], False),
    "constructor": ("Saturation", [("plant/saturation.py", "param(15.0,", "param(-15.0,")],
                    False),
}


def _line_of(fmus: dict[str, Path], member: str, text: str) -> int:
    with zipfile.ZipFile(fmus["Saturation"]) as z:
        source = z.read(f"resources/{SAT}/{member}").decode()
    return source.splitlines().index(text) + 1


def expected_lines(fmus: dict[str, Path]) -> dict[str, str]:
    n = _line_of(fmus, "plant/saturation.py", "class Saturation(Stateless):")
    where = f"(saturation.py, line {n}) at resources/{SAT}/plant/saturation.py:{n}"
    return {
        "missing_package": "VirtualVehicle needs the Python package scipy (resources/"
                           "requirements.txt lists all: pythonfmu deploy -f VirtualVehicle.fmu)",
        "bundled_module": f"Saturation cannot import its bundled code: SyntaxError: invalid "
                          f"syntax {where} (the FMU is damaged: {FRESH})",
        "older_python": f"Saturation needs Python >= 3.99 but runs in Python {RUNNING} (the "
                        f"FMU was built with Python {BUILT}: run the host with that Python)",
        "other_python": f"Saturation cannot import its bundled code: SyntaxError: invalid "
                        f"syntax {where} (the FMU was built with Python 3.99 and runs in "
                        f"Python {RUNNING}: run the host with Python 3.99 or rebuild the FMU "
                        f"with this one: python -m fmus.build Saturation)",
        "damaged_resources": f"Saturation's resources folder is damaged: resources/{SAT}/"
                             f"adapter.py is missing ({FRESH})",
        "constructor": f"Saturation cannot create its slave: ValueError: SaturationParams."
                       f"w_max = -15.0: must be > 0.0 ({FRESH}; if that does not help, report "
                       f"it with resources/build_hash.txt)",
    }


def _edited_copy(src: Path, dst: Path, edits: list[tuple[str, str | None, str | None]]) -> None:
    done = set()
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item)
            for k, (member, old, new) in enumerate(edits):
                if item.filename.startswith("resources/") and item.filename.endswith(member):
                    done.add(k)
                    if old is None:
                        break
                    text = data.decode()
                    assert old in text, (old, item.filename)
                    data = text.replace(old, new, 1).encode()
            else:
                zout.writestr(item, data)
    assert done == set(range(len(edits))), edits


@pytest.fixture(scope="module")
def fmus() -> dict[str, Path]:
    return built_fmus()


@pytest.fixture(scope="module")
def expected(fmus) -> dict[str, str]:
    return expected_lines(fmus)


@pytest.fixture(scope="module")
def no_scipy(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("no_scipy")
    (folder / "sitecustomize.py").write_text(BLOCK_SCIPY)
    return folder


@pytest.fixture(scope="module")
def cases(fmus, tmp_path_factory) -> dict[str, Path]:
    """kind -> a folder with all nine FMUs, the one of that kind edited (others linked)."""
    out = {}
    for kind, (model, edits, _) in EDITS.items():
        folder = tmp_path_factory.mktemp(kind)
        for name, path in fmus.items():
            if name == model and edits:
                _edited_copy(path, folder / path.name, edits)
            else:
                (folder / path.name).symlink_to(path)
        out[kind] = folder
    return out


def _env(kind: str, no_scipy: Path) -> dict[str, str]:
    env = dict(os.environ)
    if EDITS[kind][2]:
        env["PYTHONPATH"] = os.pathsep.join([str(no_scipy), str(ROOT)])
    return env


@pytest.mark.parametrize("kind", list(EDITS))
def test_fmpy_simulate_prints_the_reason(cases, expected, no_scipy, kind):
    """The issue's own command: `fmpy simulate X.fmu --fmi-logging` (FMU logging off)."""
    model = EDITS[kind][0]
    res = subprocess.run([sys.executable, "-m", "fmpy", "simulate",
                          str(cases[kind] / f"{model}.fmu"), "--fmi-logging"],
                         capture_output=True, text=True, env=_env(kind, no_scipy), timeout=120)
    assert res.returncode != 0 and "Failed to instantiate model" in res.stderr
    assert "fmi2Instantiate(" in res.stdout and ") -> 0x0" in res.stdout  # it returned NULL
    errors = [line for line in res.stdout.splitlines() if line.startswith("[ERROR]")]
    assert errors == [f"[ERROR] {expected[kind]}"]


FMPY_API = '''
import sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, calloc, free
from fmpy.logging import addLoggerProxy
from ctypes import byref

seen = []
def logger(env, instance, status, category, message):
    seen.append((instance.decode(), status, category.decode(), message.decode()))

cb = fmi2CallbackFunctions()
cb.logger = fmi2CallbackLoggerTYPE(logger)
cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
addLoggerProxy(byref(cb))
md = read_model_description(sys.argv[1])
from fmpy import extract
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1]),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName=sys.argv[2])
try:
    fmu.instantiate(callbacks=cb, loggingOn=False)
    print("instantiated")
except Exception as exc:
    print("failed:", exc)
for entry in seen:
    print(repr(entry))
'''


def test_fmpy_api_with_logging_off_gets_the_line_under_a_long_instance_name(
        cases, expected, no_scipy, tmp_path):
    """Logging off, and an instance name too long for the string to sit inside pythonfmu's
    logger object (the other path of fmus/startup.py's host_logger)."""
    script = tmp_path / "api.py"
    script.write_text(FMPY_API)
    name = "an_instance_name_longer_than_fifteen_characters"
    res = subprocess.run([sys.executable, str(script), str(cases["missing_package"]
                                                           / "VirtualVehicle.fmu"), name],
                         capture_output=True, text=True, env=_env("missing_package", no_scipy),
                         timeout=120)
    lines = res.stdout.splitlines()
    assert lines[0] == "failed: Failed to instantiate model", res.stderr
    assert lines[1:] == [repr((name, 3, "logStatusError", expected["missing_package"]))]


def _ssd(folder: Path) -> Path:
    return write_ssd(build_system(load_scenario("I"), "pi"), folder, folder / "system.ssd")


MASTER_KINDS = ["bundled_module", "older_python", "damaged_resources", "constructor"]


@pytest.mark.parametrize(("engine", "kind"), [("fmpy", k) for k in MASTER_KINDS]
                         + [("libcosim", "bundled_module"), ("libcosim", "damaged_resources")])
def test_run_ssd_names_the_fmu_and_its_reason_and_exits_2(cases, expected, tmp_path, engine,
                                                          kind):
    res = subprocess.run([sys.executable, "-m", "testbench.run", "--ssd", str(_ssd(cases[kind])),
                          "--engine", engine, "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 2, res.stderr
    assert res.stderr.splitlines() == [
        f"error: FMU 'sat' (Saturation.fmu) cannot start on this host: {expected[kind]}"]


MASTER_NO_SCIPY = '''
import sys
from testbench.cosim.execute import run_structure
from testbench.cosim.master import FmuStartupError
from testbench.cosim.ssd import read_system_structure

try:
    run_structure(read_system_structure(sys.argv[1]), sys.argv[2])
except FmuStartupError as exc:
    print(exc)
print("scipy" in sys.modules)
'''


@pytest.mark.parametrize("engine", ["fmpy", "libcosim"])
def test_engines_without_scipy_name_the_missing_package(cases, expected, no_scipy, tmp_path,
                                                        engine):
    """testbench.run itself needs scipy (the direct simulator), so the engines run alone."""
    script = tmp_path / "master.py"
    script.write_text(MASTER_NO_SCIPY)
    res = subprocess.run([sys.executable, str(script), str(_ssd(cases["missing_package"])),
                          engine], capture_output=True, text=True, cwd=ROOT, timeout=120,
                         env=_env("missing_package", no_scipy))
    assert res.stdout.splitlines() == [
        "FMU 'vv' (VirtualVehicle.fmu) cannot start on this host: "
        + expected["missing_package"], "False"], res.stderr


@pytest.fixture(scope="module")
def c_host_exe(tmp_path_factory) -> Path:
    return c_host.compile_host(tmp_path_factory.mktemp("c_host"))


@pytest.mark.parametrize("kind", list(EDITS))
def test_c_host_prints_the_reason(cases, expected, no_scipy, c_host_exe, tmp_path, kind):
    model = EDITS[kind][0]
    shutil.copy2(c_host_exe, tmp_path / "fmu_host")  # its work folder: compiled once
    res = c_host.run_c_host_process(cases[kind] / f"{model}.fmu", model, 0.01, 2, {}, [],
                                    workdir=tmp_path,
                                    extra_pythonpath=[str(no_scipy)] if EDITS[kind][2] else None)
    lines = res.stderr.splitlines()
    assert res.returncode == 2, res.stderr
    assert f"[Error] {model} (logStatusError): {expected[kind]}" in lines
    assert lines[-1] == f"fmu_host: {model}: fmi2Instantiate failed: {expected[kind]}"


def test_master_refuses_a_pythonfmu_fmu_without_its_entry_script(fmus, tmp_path):
    """pythonfmu 0.7.0 crashes its host when the entry script or slavemodule.txt is
    missing (our code never runs): the masters check for them before instantiating."""
    for name, path in fmus.items():
        if name == "Saturation":
            _edited_copy(path, tmp_path / path.name, [(f"{SAT}_slave.py", None, None)])
        else:
            (tmp_path / path.name).symlink_to(path)
    with pytest.raises(StructureError, match=rf"component 'sat': .*Saturation.fmu is damaged: "
                                             rf"resources/{SAT}_slave.py is missing"):
        FmpyMaster(read_system_structure(_ssd(tmp_path)))


def test_everything_present_logs_nothing(fmus, capfd):
    inst = Driven(fmus["Saturation"], name="quiet", logging=True)
    inst.set_inputs([20.0, -3.0])
    assert inst.get_outputs() == [15.0, -3.0]
    inst.free()
    assert capfd.readouterr().out == ""


def test_the_minimum_python_is_pyproject_requires_python():
    spec = re.search(r'^requires-python = "(.*)"$', (ROOT / "pyproject.toml").read_text(),
                     re.MULTILINE)
    assert spec is not None and spec.group(1) == ">=" + ".".join(map(str, MIN_PYTHON))


def test_host_logger_reads_pythonfmu_logger_layout_and_refuses_anything_else():
    """A fake of pythonfmu 0.7.0's Fmi2Logger (name at 0x10, callbacks at 0x48): the line
    reaches the callback, '%' escaped for the host's printf; a wrong layout gives None."""
    got = []
    proto = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                             ctypes.c_char_p, ctypes.c_char_p)
    callback = proto(lambda env, inst, status, cat, msg: got.append((env, inst, status, cat,
                                                                     msg)))
    functions = (ctypes.c_void_p * 5)(ctypes.cast(callback, ctypes.c_void_p).value, 0, 0, 0, 77)
    obj = (ctypes.c_char * 0x50)()
    base = ctypes.addressof(obj)
    name = b"inst"
    ctypes.c_void_p.from_address(base + 0x10).value = base + 0x20
    ctypes.c_size_t.from_address(base + 0x18).value = len(name)
    ctypes.memmove(base + 0x20, name, len(name))
    ctypes.c_void_p.from_address(base + 0x48).value = ctypes.addressof(functions)
    log = startup.host_logger({"logger": base, "instance_name": "inst"})
    log("50% of X")
    assert got == [(77, b"inst", 3, b"logStatusError", b"50%% of X")]
    assert startup.host_logger({"logger": base, "instance_name": "other"}) is None
    ctypes.c_void_p.from_address(base + 0x10).value = base + 0x28  # not the inline buffer
    assert startup.host_logger({"logger": base, "instance_name": "inst"}) is None
    assert startup.host_logger({"instance_name": "inst"}) is None


def test_a_module_outside_the_requirements_or_a_broken_package_is_named_with_the_fix():
    fmu = {"model": "M", "package": "robotfmu_m", "python": tuple(sys.version_info[:2]),
           "requirements": ("numpy",)}
    missing = ModuleNotFoundError("No module named 'tomli'", name="tomli")
    assert startup.import_failure(fmu, missing, "/nowhere") == (
        "M needs the Python module tomli (not in resources/requirements.txt: pip install tomli)")
    broken = ImportError("numpy C-extensions failed\n(details)")  # raised inside numpy
    assert startup.import_failure(fmu, broken, "/nowhere") == (
        "M cannot import its block: ImportError: numpy C-extensions failed (details) (a "
        "package it imports is broken here; resources/requirements.txt lists them: "
        "pythonfmu deploy -f M.fmu)")
    fmu["python"] = (3, 99)
    assert startup.import_failure(fmu, missing, "/nowhere") == (
        "M needs the Python module tomli (pip install tomli, or run the host with Python "
        f"3.99: the FMU was built with Python 3.99 and runs in Python {RUNNING})")
