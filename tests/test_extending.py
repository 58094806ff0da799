"""Bring your own controller (docs/extending.md): a TTC written to a temporary package,
registered with the one call fmus.catalogue.register_ttc and no edit of the project's
files, runs as `--controller toy` (direct engine), under the fmpy master from an FMU built
out of that package (equal to the direct simulator bit for bit), takes `--set toy.PARAM`,
appears in table3.md as a reference and is accepted by a sweep grid."""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import zipfile

import numpy as np
import pytest

from fmus import catalogue
from testbench.scenarios.loader import load_scenario

from .fmu_support import ROOT, built_fmus

TOY = '''"""A minimal TTC: speed towards the reference, turn towards it."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ._params import param, validate, wrap_angle


@dataclass(frozen=True)
class ToyParams:
    K: float = param(2.0, "1/s", "gain on the distance to the reference", lo=0.0, tunable=True)
    K_phi: float = param(3.0, "1/s", "gain on the bearing of the reference", lo=0.0)
    K_i: float = param(0.1, "1/s", "gain on the integral of the distance", lo=0.0)


class ToyTtc:
    INPUTS = (
        ("x_ref", "m", "desired x"), ("y_ref", "m", "desired y"),
        ("vx_ref", "m/s", "desired velocity x"), ("vy_ref", "m/s", "desired velocity y"),
        ("x", "m", "measured x"), ("y", "m", "measured y"), ("phi", "rad", "measured heading"),
    )
    _ALL = tuple(n for n, _, _ in INPUTS)
    OUTPUTS = (("wLt", "rad/s", "left wheel command", _ALL),
               ("wDt", "rad/s", "right wheel command", _ALL))
    Params = ToyParams

    def __init__(self, params=None):
        self.params = params if params is not None else ToyParams()
        validate(self.params)
        self.reset()

    def reset(self):
        self.integral = 0.0

    def outputs(self, t, u):
        p = self.params
        x_ref, y_ref, vx, vy, x, y, phi = u
        d = math.hypot(x_ref - x, y_ref - y)
        v = math.hypot(vx, vy) + p.K * d + p.K_i * self.integral
        w = p.K_phi * wrap_angle(math.atan2(y_ref - y, x_ref - x) - phi)
        return ((v - 0.15 * w) / 0.06, (v + 0.15 * w) / 0.06)

    def step(self, t, dt, u):
        self.integral += math.hypot(u[0] - u[4], u[1] - u[5]) * dt

    def get_state(self):
        return {"integral": self.integral}

    def set_state(self, state):
        self.integral = float(state["integral"])
'''


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """The package byo_ttc (the toy and a copy of the shared _params.py) on sys.path,
    registered as TTC 'toy'; the registry is restored afterwards."""
    root = tmp_path_factory.mktemp("byo")
    pkg = root / "byo_ttc"
    pkg.mkdir()
    (pkg / "__init__.py").write_text('"""A user\'s own controllers."""\n')
    (pkg / "toy.py").write_text(TOY)
    shutil.copyfile(ROOT / "controllers" / "_params.py", pkg / "_params.py")
    saved = (list(catalogue.FMUS), dict(catalogue.BY_NAME), dict(catalogue.TTCS),
             set(catalogue.REFERENCES))
    sys.path.insert(0, str(root))
    try:
        from byo_ttc.toy import ToyTtc

        catalogue.register_ttc("toy", ToyTtc)  # the one registration line
        yield root
    finally:
        sys.path.remove(str(root))
        for name in [m for m in sys.modules if m.split(".")[0] == "byo_ttc"]:
            del sys.modules[name]
        catalogue.FMUS[:] = saved[0]
        for d, old in ((catalogue.BY_NAME, saved[1]), (catalogue.TTCS, saved[2])):
            d.clear()
            d.update(old)
        catalogue.REFERENCES.clear()
        catalogue.REFERENCES.update(saved[3])


def _short(name: str, t_end: float = 6.0):
    return dataclasses.replace(load_scenario(name), t_end=t_end)


def test_the_registered_toy_is_a_controller_with_derived_connections(toy):
    from testbench.loop.system import TTC_CLASSES, build_system

    assert "toy" in TTC_CLASSES and TTC_CLASSES["toy"].__module__ == "byo_ttc.toy"
    system = build_system(_short("I"), "toy", settings={"toy.K": "1.5"})
    assert system.component("ttc").params.K == 1.5 and system.component("ttc").model_name == \
        "ToyTtc"
    into_ttc = sorted((s, sv, dv) for s, sv, d, dv in system.connections if d == "ttc")
    assert into_ttc == [("plant", "phi_meas", "phi"), ("plant", "x_meas", "x"),
                        ("plant", "y_meas", "y"), ("vv", "vx_ref", "vx_ref"),
                        ("vv", "vy_ref", "vy_ref"), ("vv", "x_ref", "x_ref"),
                        ("vv", "y_ref", "y_ref")]
    # a setting for another TTC is no error in a toy run (it addresses other runs)
    build_system(_short("I"), "toy", settings={"pi.Kp": "3"})


def test_toy_fmu_built_from_its_package_equals_the_direct_simulator(toy, tmp_path):
    from fmpy.validation import validate_fmu

    from fmus.build import build_all
    from testbench.cosim.master import FmpyMaster
    from testbench.cosim.ssd import read_system_structure
    from testbench.loop.direct import simulate
    from testbench.loop.ssp_export import write_ssd
    from testbench.loop.system import build_system

    fmu_dir = tmp_path / "fmus"
    fmu = build_all(fmu_dir, ["ToyTtc"], verbose=False)["ToyTtc"]
    assert not validate_fmu(str(fmu))
    with zipfile.ZipFile(fmu) as z:  # the toy's own sources went in, under a private name
        assert "resources/robotfmu_toyttc/byo_ttc/toy.py" in z.namelist()
        assert "resources/robotfmu_toyttc/byo_ttc/_params.py" in z.namelist()
    for name, path in built_fmus().items():
        if name != "ToyTtc":
            shutil.copyfile(path, fmu_dir / path.name)
    system = build_system(_short("II"), "toy", settings={"toy.K": "1.5"})
    fmi = FmpyMaster(read_system_structure(write_ssd(system, fmu_dir, tmp_path / "s.ssd"))).run()
    ref = simulate(system)
    assert sorted(fmi.names) == sorted(ref.names) and "ttc.wLt" in ref.names
    np.testing.assert_array_equal(fmi.t, ref.t)
    for name in ref.names:
        np.testing.assert_array_equal(fmi[name], ref[name], err_msg=name)


def test_run_cli_takes_controller_toy_and_marks_it_a_reference(toy, tmp_path, capsys):
    from testbench.run import main

    out = tmp_path / "out"
    code = main(["--scenario", "I", "--controller", "toy", "--engine", "direct", "--jobs", "1",
                 "--set", "toy.K_phi=2.5", "--no-figures", "--out", str(out)])
    capsys.readouterr()
    (rec,) = json.loads((out / "summary.json").read_text())
    assert rec["controller"] == "toy" and rec["steps"] == 3500
    # no [acceptance.toy] table: only a zero collision rate is guarded, and the verdict
    # follows it
    assert [c["name"] for c in rec["guards"]] == ["max_collision_rate"]
    assert code == (1 if rec["collision"] else 0)
    assert "| I | TOY (reference) | - |" in (out / "table3.md").read_text()


def test_sweep_grid_accepts_the_toy_and_its_parameters(toy, tmp_path):
    from testbench.sweep.grid import GridError, load_grid

    grid = tmp_path / "g.toml"
    grid.write_text('[sweep]\nscenarios = ["I"]\ncontrollers = ["toy", "pi"]\nseeds = [1]\n'
                    'engine = "direct"\n[axes]\n"toy.K" = [1.0, 2.0]\n')
    assert len(list(load_grid(grid).runs())) == 3  # toy: two cells, pi: one
    grid.write_text('[sweep]\nscenarios = ["I"]\ncontrollers = ["toy"]\nseeds = [1]\n'
                    '[axes]\n"toy.nope" = [1.0]\n')
    with pytest.raises(GridError, match="toy.nope"):
        load_grid(grid)


def test_a_ttc_whose_input_has_no_source_is_refused(toy):
    from testbench.loop.system import SettingError, ttc_connections

    class Odd:
        INPUTS = (("x_ref", "m", ""), ("wind", "m/s", ""))
        OUTPUTS = (("wLt", "rad/s", "", ()), ("wDt", "rad/s", "", ()))

    with pytest.raises(SettingError, match="'wind'"):
        ttc_connections(Odd)


def test_register_ttc_refuses_taken_and_bad_names(toy):
    with pytest.raises(ValueError, match="taken"):
        catalogue.register_ttc("pi", "controllers.kanayama_ttc:KanayamaTtc")
    for bad in ("ttc", "all", "no-dash"):
        with pytest.raises(ValueError, match="identifier"):
            catalogue.register_ttc(bad, "controllers.kanayama_ttc:KanayamaTtc")
    with pytest.raises(ValueError, match="package"):
        catalogue.register_ttc("loose", "toplevel:Thing")
