"""testbench.libcosim_engine: libcosim's Jacobi stepping, time alignment, start values, errors."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from fmus.bundle import PYTHONFMU_KEEPALIVE

try:
    from testbench.cosim.libcosim_engine import run_libcosim
except ImportError:  # project root not on sys.path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from testbench.cosim.libcosim_engine import run_libcosim

# Unique module names: in-process pythonfmu FMUs share sys.modules with this interpreter.
SOURCES = {
    "LcClock": """
        from pythonfmu import Fmi2Causality, Fmi2Slave, Real


        class LcClock(Fmi2Slave):
            # t = communication time seen by the FMU; after a step: current_time + step_size.
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.t = -1.0
                self.steps = 0.0
                self.register_variable(Real("t", causality=Fmi2Causality.output))
                self.register_variable(Real("steps", causality=Fmi2Causality.output))

            def setup_experiment(self, start_time, stop_time=None, tolerance=None):
                self.t = start_time

            def do_step(self, current_time, step_size):
                self.t = current_time + step_size
                self.steps += 1
                return True
        """,
    "LcGain": """
        import numpy as np
        from pythonfmu import (
            Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String,
        )


        class LcGain(Fmi2Slave):
            # y = k*u + x + offset (direct feed-through); x integrates u (explicit Euler).
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.u = 0.0
                self.k = 2.0
                self.x = 0.0
                self.y = 0.0
                self.n = 0
                self.flag = False
                self.label = ""
                self.fail_after = -1
                self.count = 0
                tunable = dict(causality=Fmi2Causality.parameter,
                               variability=Fmi2Variability.tunable)
                self.register_variable(Real("u", causality=Fmi2Causality.input))
                self.register_variable(Real("k", **tunable))
                self.register_variable(Real("x", causality=Fmi2Causality.output))
                self.register_variable(Real("y", causality=Fmi2Causality.output))
                self.register_variable(Integer("n", **tunable))
                self.register_variable(Boolean("flag", **tunable))
                self.register_variable(String("label", **tunable))
                self.register_variable(Integer("fail_after", **tunable))

            def _out(self):
                offset = self.n + (10.0 if self.flag else 0.0) + 100.0 * len(self.label)
                self.y = float(np.float64(self.k) * self.u + self.x + offset)

            def exit_initialization_mode(self):
                self._out()
                return True

            def do_step(self, current_time, step_size):
                self.count += 1
                if self.count == self.fail_after:
                    return False
                self.x += self.u * step_size
                self._out()
                return True
        """,
}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """Build the FMUs in a subprocess so the builder's imports stay out of this interpreter."""
    d = tmp_path_factory.mktemp("libcosim_fmus")
    out = {}
    for name, src in SOURCES.items():
        script = d / f"{name}.py"
        script.write_text(PYTHONFMU_KEEPALIVE + textwrap.dedent(src))
        subprocess.run(
            [sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(d)],
            check=True,
            capture_output=True,
            timeout=120,
        )
        out[name] = str(d / f"{name}.fmu")
    return out


def test_time_alignment_and_jacobi_delay(fmus: dict[str, str]) -> None:
    # clk -> g1.u ; g1.y -> g2.u. g2 is listed first: order must not matter for Jacobi.
    t0, h, n = 1.0, 0.25, 4
    t, v = run_libcosim(
        {"g2": fmus["LcGain"], "clk": fmus["LcClock"], "g1": fmus["LcGain"]},
        {("g2", "k"): 1.0},
        [("clk", "t", "g1", "u"), ("g1", "y", "g2", "u")],
        h,
        n,
        [("clk", "t"), ("clk", "steps"), ("g1", "u"), ("g1", "x"), ("g1", "y"), ("g2", "u")],
        start_time=t0,
    )
    tk = t0 + h * np.arange(n + 1)
    np.testing.assert_array_equal(t, tk)
    # Index 0 is after initialisation; index k after the step ending at t_k.
    np.testing.assert_allclose(v[("clk", "t")], tk)
    np.testing.assert_array_equal(v[("clk", "steps")], np.arange(n + 1))
    # An input recorded at t_k is what the FMU used in (t_{k-1}, t_k]: the source at t_{k-1}
    # (at index 0: the source's value after initialisation).
    u1 = np.concatenate([[t0], tk[:-1]])
    np.testing.assert_allclose(v[("g1", "u")], u1)
    x1 = np.concatenate([[0.0], np.cumsum(u1[1:] * h)])
    np.testing.assert_allclose(v[("g1", "x")], x1)
    y1 = 2.0 * u1 + x1
    np.testing.assert_allclose(v[("g1", "y")], y1)
    # Feed-through chain: one more step of delay per connection (no Gauss-Seidel ordering).
    np.testing.assert_allclose(v[("g2", "u")][1:], y1[:-1])
    # Index 0 of an input is what it got in initialisation mode; LcGain computes y only in
    # exit_initialization_mode, so g2.u still shows 0 there although step 1 uses y1[0].
    assert v[("g2", "u")][0] == 0.0


def test_start_values_of_all_types(fmus: dict[str, str]) -> None:
    params = {("g", "k"): 3, ("g", "u"): 0.5, ("g", "n"): 2, ("g", "flag"): True}
    params[("g", "label")] = "ab"
    _, v = run_libcosim({"g": fmus["LcGain"]}, params, [], 0.5, 2, [("g", "y"), ("g", "x")])
    np.testing.assert_allclose(v[("g", "x")], [0.0, 0.25, 0.5])
    np.testing.assert_allclose(v[("g", "y")], 3 * 0.5 + v[("g", "x")] + 2 + 10 + 200)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"record": [("g", "nope")]}, "component 'g' has no variable 'nope'"),
        ({"record": [("zz", "y")]}, "unknown component 'zz'"),
        ({"parameters": {("g", "n"): 1.5}}, "g.n is Integer"),
        ({"parameters": {("g", "missing"): 1.0}}, "component 'g' has no variable 'missing'"),
        ({"connections": [("g", "n", "g", "u")]}, "g.n is INTEGER"),
        ({"step_size": 1e-10 / 3}, "whole number of nanoseconds"),
        ({"n_steps": 0}, "n_steps"),
    ],
)
def test_bad_arguments_raise_value_error(fmus: dict[str, str], kwargs: dict, match: str) -> None:
    args = dict(fmus={"g": fmus["LcGain"]}, parameters={}, connections=[], step_size=0.1)
    args.update(n_steps=2, record=[])
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        run_libcosim(**args)


def test_load_and_step_failures_name_the_component(fmus: dict[str, str], tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="component 'a'.*does not exist"):
        run_libcosim({"a": str(tmp_path / "missing.fmu")}, {}, [], 0.1, 1, [])
    not_a_zip = tmp_path / "bad.fmu"
    not_a_zip.write_text("not a zip")
    with pytest.raises(RuntimeError, match="component 'b': libcosim cannot load"):
        run_libcosim({"b": str(not_a_zip)}, {}, [], 0.1, 1, [])
    with pytest.raises(RuntimeError, match=r"t=0\.2 s.*flaky: Step not complete"):
        run_libcosim(
            {"ok": fmus["LcGain"], "flaky": fmus["LcGain"]},
            {("flaky", "fail_after"): 3},
            [],
            0.1,
            5,
            [("flaky", "y")],
        )
    # The process stays usable after a failed run.
    _, v = run_libcosim({"g": fmus["LcGain"]}, {("g", "u"): 1.0}, [], 0.1, 2, [("g", "x")])
    np.testing.assert_allclose(v[("g", "x")], [0.0, 0.1, 0.2])


def test_same_fmu_in_fmpy_then_libcosim_in_one_process(fmus: dict[str, str]) -> None:
    import fmpy

    res = fmpy.simulate_fmu(
        fmus["LcGain"],
        start_values={"u": 1.0},
        stop_time=0.3,
        step_size=0.1,
        output_interval=0.1,
        output=["x"],
    )
    _, v = run_libcosim({"g": fmus["LcGain"]}, {("g", "u"): 1.0}, [], 0.1, 3, [("g", "x")])
    np.testing.assert_allclose(v[("g", "x")], res["x"], atol=1e-12)
