"""A process that has run our FMUs exits cleanly (pythonfmu 0.7.0 exit-time heap bug).

The bug writes into freed memory at process exit and aborts only now and then, so a
rerun loop would be a flaky test. valgrind sees every such write deterministically: each
case runs a short script under valgrind and looks for an error whose stack is in the
binary's ``finalizePythonInterpreter``. The control case (the same FMU with the guard's call cut
out of its adapter) shows that the check finds the bug when it is there.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

from .fmu_support import ROOT, built_fmus

LIBCOSIM = """
import sys
from testbench.cosim.libcosim_engine import run_libcosim
t, v = run_libcosim({"s": sys.argv[1]}, {}, [], 0.01, 5, [("s", "wL_s")])
print("rows", len(t))
"""
TWO_EXTRACTIONS = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
md = read_model_description(sys.argv[1])
for i in range(2):  # two libraries of one FMU, both kept loaded, as a host may do
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1]),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"i{i}")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.doStep(0.0, 0.01)
    f.terminate()
    f.fmi2FreeInstance(f.component)
print("rows", 6)
"""
SIMULATE = """
import sys
from fmpy import simulate_fmu
rows = simulate_fmu(sys.argv[1], stop_time=0.05, step_size=0.01)
print("rows", len(rows))
"""


GUARD_CALL = 'guard_pythonfmu_exit(kwargs.get("resources"))'


def _without_guard(fmu: Path, dest: Path) -> Path:
    """The same FMU, its adapter no longer calling guard_pythonfmu_exit."""
    cut = 0
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as out:
        for item in src.infolist():
            data = src.read(item)
            if item.filename.endswith("/adapter.py"):
                text = data.decode()
                cut += text.count(GUARD_CALL)
                data = text.replace(GUARD_CALL, "None").encode()
            out.writestr(item, data)
    assert cut == 1
    return dest


def _valgrind(script: str, fmu: Path, tmp_path: Path, name: str) -> subprocess.Popen:
    path = tmp_path / f"{name}.py"
    path.write_text(script)
    log = tmp_path / f"{name}.valgrind"
    return subprocess.Popen(
        ["valgrind", "--undef-value-errors=no", f"--log-file={log}", sys.executable,
         str(path), str(fmu)], cwd=ROOT, stdout=subprocess.PIPE, text=True,
        env={"PYTHONMALLOC": "malloc", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)})


def _exit_errors(log: Path) -> int:
    """valgrind error records whose stack passes through finalizePythonInterpreter."""
    records = re.split(r"\n==\d+== \n", log.read_text())
    return sum("finalizePythonInterpreter" in r and ("Invalid" in r or "free'd" in r)
               for r in records)


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_fmu_exits_cleanly_in_plain_fmpy_and_the_check_sees_the_bug(tmp_path):
    ours = built_fmus()["Saturation"]
    bare = _without_guard(ours, tmp_path / "Saturation.fmu")
    cases = {
        # our FMU, in a Python host that knows nothing of the bug
        "guarded": (SIMULATE, ours),
        # the same FMU extracted twice into one process: each library guarded
        "twice": (TWO_EXTRACTIONS, ours),
        # control: without the guard the write into freed memory must be seen
        "bare": (SIMULATE, bare),
        # a guard-less pythonfmu FMU loaded by our libcosim engine: its guard covers it
        "swept": (LIBCOSIM, bare),
    }
    procs = {n: _valgrind(s, f, tmp_path, n) for n, (s, f) in cases.items()}
    found = {}
    for name, proc in procs.items():
        out, _ = proc.communicate(timeout=600)
        assert proc.returncode == 0 and "rows 6" in out, (name, out)
        found[name] = _exit_errors(tmp_path / f"{name}.valgrind")
    assert found["bare"] >= 1, found
    assert found["guarded"] == found["twice"] == found["swept"] == 0, found


def test_guard_holds_exactly_the_loaded_fmu_libraries(tmp_path):
    """In a fresh process: nothing before an FMU is loaded, its library after."""
    fmu = built_fmus()["OutputFilter"]
    script = tmp_path / "sweep.py"
    script.write_text(textwrap.dedent("""
        import sys
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from testbench.cosim import pythonfmu_exit as p
        before = p.guard_loaded()
        md = read_model_description(sys.argv[1])
        f = FMU2Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1]),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="i")
        f.instantiate()
        print(len(before), *p.guard_loaded(), len(p.guard_loaded()))
        f.fmi2FreeInstance(f.component)
        """))
    res = subprocess.run([sys.executable, str(script), str(fmu)], capture_output=True,
                         text=True, cwd=ROOT, check=True)
    n_before, *held, n_again = res.stdout.split()
    assert n_before == "0" and n_again == "0"  # nothing before; each library held once
    assert len(held) == 1 and held[0].endswith("/binaries/linux64/OutputFilter.so")

