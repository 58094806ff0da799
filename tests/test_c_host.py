"""A pythonfmu FMU must also run in a plain C FMI 2.0 importer (tests/c_host/fmu_host.c)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from fmus.bundle import PYTHONFMU_KEEPALIVE

_spec = importlib.util.spec_from_file_location(
    "fmu_c_host", Path(__file__).parent / "c_host" / "host.py"
)
c_host = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(c_host)
run_c_host = c_host.run_c_host

# numpy is imported inside the FMU; numpy_ok = 1 shows the embedded interpreter found *this*
# interpreter's numpy (not e.g. the base installation's).
FMU_SOURCE = textwrap.dedent(
    f"""
    import numpy as np
    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


    class CHostIntegrator(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.u = 0.0
            self.gain = 2.0
            self.x = 0.0
            self.y = 0.0
            self.numpy_ok = 0.0
            self.register_variable(Real("u", causality=Fmi2Causality.input))
            self.register_variable(
                Real("gain", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)
            )
            self.register_variable(Real("x", causality=Fmi2Causality.output))
            self.register_variable(Real("y", causality=Fmi2Causality.output))
            self.register_variable(Real("numpy_ok", causality=Fmi2Causality.output))

        def do_step(self, current_time, step_size):
            self.x = float(np.add(self.x, self.u * step_size))
            self.y = self.gain * self.u + self.x
            self.numpy_ok = 1.0 if np.__file__ == {np.__file__!r} else -1.0
            return True
    """
)
U, GAIN, X, Y, NUMPY_OK = 0, 1, 2, 3, 4  # value references in registration order


@pytest.fixture(scope="module")
def fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("chost_fmu")
    script = d / "CHostIntegrator.py"
    script.write_text(PYTHONFMU_KEEPALIVE + FMU_SOURCE)
    subprocess.run(
        [sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(d)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    return d / "CHostIntegrator.fmu"


def test_c_host_runs_pythonfmu_with_numpy(fmu: Path, tmp_path: Path) -> None:
    rows = run_c_host(
        fmu, "CHostIntegrator", 0.1, 4, {U: 1.5}, [U, X, Y, NUMPY_OK], workdir=tmp_path
    )
    expected = [[0.1 * k, 1.5, 0.15 * k, 2.0 * 1.5 + 0.15 * k, 1.0] for k in range(1, 5)]
    np.testing.assert_allclose(rows, expected, rtol=0, atol=1e-12)


def test_c_host_sets_parameter_and_default_gain(fmu: Path, tmp_path: Path) -> None:
    rows = run_c_host(fmu, "CHostIntegrator", 0.5, 2, {U: -2.0, GAIN: 3.0}, [Y], workdir=tmp_path)
    np.testing.assert_allclose(
        rows, [[0.5, 3.0 * -2.0 - 1.0], [1.0, 3.0 * -2.0 - 2.0]], rtol=0, atol=1e-12
    )


def test_c_host_without_libpython_fails_clearly(fmu: Path, tmp_path: Path) -> None:
    """Documents why embedding_env() preloads libpython: the FMU binary does not link it."""
    rows = run_c_host(fmu, "CHostIntegrator", 0.1, 1, {}, [], workdir=tmp_path)  # compiles + unzips
    assert rows == [[0.1]]
    unzipped = tmp_path / "CHostIntegrator_unzipped"
    env = c_host.embedding_env()
    del env["LD_PRELOAD"]
    res = subprocess.run(
        [str(tmp_path / "fmu_host"), str(unzipped), "CHostIntegrator", "0.1", "1"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert res.returncode != 0
    assert "undefined symbol" in res.stderr
