"""Scenario files: the built-in ones load with the paper's values; malformed ones (and bad
--set options) are refused by the CLI with exit status 2 and one line, no traceback."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.virtual_vehicle import VehicleParams, VirtualVehicle
from testbench.scenarios.loader import BUILT_IN, ScenarioError, load_scenario

B = 0.15  # body radius (2b = 0.30 m)


# ------------------------------------------------------------------ built-ins

@pytest.mark.parametrize("name", ["I", "II", "III"])
def test_builtin_scenario_loads_with_the_papers_values(name):
    assert name in BUILT_IN
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.start[:2] == (1.85, 4.3)
    assert sc.start[2] == pytest.approx(-3.0 * math.pi / 4.0, abs=1e-15)
    assert sc.waypoints[0] == (2.0, 4.5) and sc.waypoints[-1] == (4.5, 0.5)
    assert len(sc.obstacles) == 7
    assert all(o.r > 0.0 for o in sc.obstacles)
    assert 30.0 <= sc.t_end <= 40.0  # "about 35 s"
    assert sc.steps * sc.ts == pytest.approx(sc.t_end, rel=1e-12)
    assert set(sc.acceptance) == {"pi", "flc", "kanayama"}


def _path(sc, n=3001):
    """Positions of the virtual vehicle over [0, t_end] (times, x, y)."""
    vv = VirtualVehicle(VehicleParams(
        waypoints="; ".join(f"{x!r} {y!r}" for x, y in sc.waypoints), T_travel=sc.T_travel))
    t = np.linspace(0.0, sc.t_end, n)
    xy = np.array([vv.outputs(float(tk))[:2] for tk in t])
    return t, xy[:, 0], xy[:, 1]


def _perfect_tracking_clearance(sc, obstacles):
    """Gap between a robot body on the desired trajectory and the obstacles, per time."""
    t, x, y = _path(sc)
    return np.min([np.hypot(x - (o.x + o.vx * t), y - (o.y + o.vy * t)) - o.r - B
                   for o in obstacles], axis=0)


def test_scenario_I_trajectory_is_collision_free():
    sc = load_scenario("I")
    assert all(o.vx == 0.0 and o.vy == 0.0 for o in sc.obstacles)
    assert np.min(_perfect_tracking_clearance(sc, sc.obstacles)) > 0.0


def test_scenario_II_moves_obstacles_1_2_3_6_into_the_path():
    one, two = load_scenario("I"), load_scenario("II")
    assert two.waypoints == one.waypoints and two.start == one.start
    assert two.T_travel == one.T_travel
    moved = [i + 1 for i, (a, b) in enumerate(zip(one.obstacles, two.obstacles)) if a != b]
    assert moved == [1, 2, 3, 6]
    for i in (0, 1, 2, 5):  # "slightly": well under a metre
        a, b = one.obstacles[i], two.obstacles[i]
        assert 0.0 < math.hypot(a.x - b.x, a.y - b.y) < 0.5 and a.r == b.r
    # built so that the OAC matters: perfect tracking would hit each moved obstacle
    for i in (0, 1, 2, 5):
        assert np.min(_perfect_tracking_clearance(two, [two.obstacles[i]])) < 0.0


def test_scenario_III_has_obstacles_moving_across_the_trajectory():
    one, three = load_scenario("I"), load_scenario("III")
    assert three.waypoints == one.waypoints and three.start == one.start
    moving = [o for o in three.obstacles if (o.vx, o.vy) != (0.0, 0.0)]
    assert len(moving) >= 2
    _, px, py = _path(three)
    t = np.linspace(0.0, three.t_end, 701)
    for o in moving:
        # starts off the path, and at some time its body covers a point of the path
        cx, cy = o.x + o.vx * t, o.y + o.vy * t
        gap = np.hypot(cx[:, None] - px[None, :], cy[:, None] - py[None, :]).min(axis=1)
        assert gap[0] > o.r and gap.min() < o.r
        # the layout at t = 0 is Scenario I's
        assert any((o.x, o.y, o.r) == (a.x, a.y, a.r) for a in one.obstacles)


# ------------------------------------------------------- malformed files via CLI

BASE = """\
name = "T"
description = "a small valid scenario"
t_end = 0.5
ts = 0.01
seed = 3

[arena]
x_min = 0.0
x_max = 6.0
y_min = 0.0
y_max = 6.0

[robot]
x0 = 1.85
y0 = 4.3
phi0_deg = -135.0

[trajectory]
waypoints = [[2.0, 4.5], [1.4, 3.7], [4.5, 0.5]]
T_travel = 30.0

[[obstacles]]
x = 3.0
y = 3.0
r = 0.2
vx = 0.0
vy = 0.0
note = "one"

[acceptance.flc]
max_collision_rate = 0.0
"""


def _edit(old: str, new: str):
    def f(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)
    return f


# id -> (edit of BASE, text the error line must contain besides the file name)
BAD_FILES = {
    "unknown_top_key": (_edit('seed = 3\n', 'seed = 3\ncolour = "red"\n'), "colour"),
    "unknown_robot_key": (_edit("x0 = 1.85\n", "x0 = 1.85\nz0 = 1.0\n"), "robot.z0"),
    "unknown_obstacle_key": (_edit('note = "one"\n', 'note = "one"\nmass = 3\n'),
                             "obstacles[0].mass"),
    "unknown_acceptance_key": (_edit("max_collision_rate = 0.0\n",
                                     "max_collision_rate = 0.0\nmax_speed = 1\n"),
                               "acceptance.flc.max_speed"),
    "old_acceptance_key": (_edit("max_collision_rate = 0.0\n", "no_collision = true\n"),
                           "acceptance.flc.no_collision"),
    "collision_rate_above_one": (_edit("max_collision_rate = 0.0\n",
                                       "max_collision_rate = 1.5\n"),
                                 "acceptance.flc.max_collision_rate"),
    "negative_radius": (_edit("r = 0.2\n", "r = -0.2\n"), "obstacles[0].r"),
    "zero_radius": (_edit("r = 0.2\n", "r = 0\n"), "obstacles[0].r"),
    "start_outside_arena": (_edit("x0 = 1.85\n", "x0 = 7.5\n"), "robot.x0"),
    "waypoint_outside_arena": (_edit("[1.4, 3.7]", "[1.4, -3.7]"), "trajectory.waypoints[1]"),
    "obstacle_outside_arena": (_edit("x = 3.0\n", "x = 30.0\n"), "obstacles[0]"),
    "non_numeric_ts": (_edit("ts = 0.01\n", 'ts = "fast"\n'), "ts"),
    "non_numeric_obstacle_x": (_edit("x = 3.0\n", 'x = "left"\n'), "obstacles[0].x"),
    "boolean_heading": (_edit("phi0_deg = -135.0\n", "phi0_deg = true\n"), "robot.phi0_deg"),
    "bad_point": (_edit("[1.4, 3.7]", "[1.4, 3.7, 1.0]"), "trajectory.waypoints[1]"),
    "missing_t_end": (_edit("t_end = 0.5\n", ""), "t_end"),
    "missing_robot_y0": (_edit("y0 = 4.3\n", ""), "robot.y0"),
    "missing_trajectory": (_edit("[trajectory]\nwaypoints = [[2.0, 4.5], [1.4, 3.7], [4.5, 0.5]]"
                                 "\nT_travel = 30.0\n", ""), "trajectory"),
    "missing_obstacle_radius": (_edit("r = 0.2\n", ""), "obstacles[0].r"),
    "negative_travel_time": (_edit("T_travel = 30.0", "T_travel = -3.0"), "trajectory.T_travel"),
    "t_end_not_whole_steps": (_edit("t_end = 0.5\n", "t_end = 0.505\n"), "t_end"),
    "negative_seed": (_edit("seed = 3\n", "seed = -1\n"), "seed"),
    "toml_syntax_error": (_edit("x_max = 6.0\n", "x_max = = 6.0\n"), "line"),
    "set_unknown_parameter": (lambda s: s + '\n[set]\n"cc.nope" = 1\n', "cc.nope"),
    "set_unknown_block": (lambda s: s + '\n[set]\n"foo.x" = 1\n', "foo"),
    "set_bad_value": (lambda s: s + '\n[set]\n"cc.d_c" = "abc"\n', "cc.d_c"),
    "set_unknown_ttc_parameter": (lambda s: s + '\n[set]\n"ttc.nope" = 1\n', "ttc.nope"),
}

BAD_SETS = {
    "unknown_block": (["--set", "foo.x=1"], "foo"),
    "unknown_parameter": (["--set", "cc.nope=1"], "cc.nope"),
    "non_numeric_value": (["--set", "cc.d_c=abc"], "cc.d_c"),
    "out_of_range_value": (["--set", "cc.d_c=-1"], "d_c"),
    "no_equals_sign": (["--set", "cc.d_c"], "cc.d_c"),
    "no_block": (["--set", "Kp=3"], "Kp"),
}


def _cli(args: list[str], cwd: Path, out: str = "out") -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "testbench.run", "--engine", "direct",
                             "--out", str(cwd / out), *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def cli_results(tmp_path_factory):
    """Start every refused command at once (each is a fresh interpreter) and collect them."""
    root = tmp_path_factory.mktemp("bad_scenarios")
    procs = {}
    good = root / "good.toml"
    good.write_text(BASE)
    procs["good"] = (good, _cli(["--scenario", str(good), "--controller", "flc"], root))
    for key, (edit, _) in BAD_FILES.items():
        path = root / f"{key}.toml"
        path.write_text(edit(BASE))
        procs[key] = (path, _cli(["--scenario", str(path), "--controller", "flc"], root, key))
    for key, (extra, _) in BAD_SETS.items():
        procs["set:" + key] = (None, _cli(["--scenario", "I", *extra], root))
    out = {}
    for key, (path, p) in procs.items():
        stdout, stderr = p.communicate(timeout=120)
        out[key] = (path, p.returncode, stdout, stderr)
    return out


def test_base_file_is_valid(cli_results):
    """The malformed files below differ from an accepted one by one edit."""
    _, code, stdout, stderr = cli_results["good"]
    assert code == 0, stderr
    assert stderr == ""


def _check_one_line(code: int, stderr: str, *needles: str) -> None:
    assert code == 2, stderr
    assert "Traceback" not in stderr
    lines = stderr.strip("\n").splitlines()
    assert len(lines) == 1, stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.mark.parametrize("key", list(BAD_FILES))
def test_bad_scenario_file_is_refused(cli_results, key):
    path, code, stdout, stderr = cli_results[key]
    _check_one_line(code, stderr, str(path), BAD_FILES[key][1])
    assert not (path.parent / key).exists()  # refused before anything is written


@pytest.mark.parametrize("key", list(BAD_SETS))
def test_bad_set_option_is_refused(cli_results, key):
    _, code, stdout, stderr = cli_results["set:" + key]
    _check_one_line(code, stderr, BAD_SETS[key][1])


def test_missing_file_is_refused(tmp_path):
    p = _cli(["--scenario", str(tmp_path / "nowhere.toml")], tmp_path)
    _, stderr = p.communicate(timeout=120)
    _check_one_line(p.returncode, stderr, str(tmp_path / "nowhere.toml"))


def test_loader_names_file_and_field(tmp_path):
    path = tmp_path / "neg.toml"
    path.write_text(BASE.replace("r = 0.2\n", "r = -0.2\n"))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(str(path))
    assert exc.value.field_name == "obstacles[0].r" and exc.value.path == str(path)
    assert "\n" not in str(exc.value)
