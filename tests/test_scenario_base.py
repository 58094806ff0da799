"""`base = "other.toml"`: a scenario built on another, tables merged, arrays replaced."""

from __future__ import annotations

from pathlib import Path

import pytest

from testbench.scenarios.loader import SCENARIO_DIR, ScenarioError, load_scenario


def test_builtin_II_and_III_share_scenario_I_except_obstacles():
    one, two, three = (load_scenario(n) for n in ("I", "II", "III"))
    for other in (two, three):
        assert (other.t_end, other.ts, other.seed, other.arena, other.start, other.waypoints,
                other.T_travel) == (one.t_end, one.ts, one.seed, one.arena, one.start,
                                    one.waypoints, one.T_travel)
    moved = [i for i, (a, b) in enumerate(zip(one.obstacles, two.obstacles)) if a != b]
    assert moved == [0, 1, 2, 5]  # obstacles 1, 2, 3 and 6 (the paper)
    moving = [i for i, o in enumerate(three.obstacles) if o.vx or o.vy]
    assert moving == [3, 4]
    assert two.acceptance["pi"] != one.acceptance["pi"]


def test_user_file_on_a_builtin_base_overrides_one_table_key(tmp_path: Path):
    f = tmp_path / "mine.toml"
    f.write_text(f'base = "{(SCENARIO_DIR / "scenario_I.toml").as_posix()}"\nname = "mine"\n'
                 "seed = 7\n[robot]\nx0 = 1.9\n")
    sc = load_scenario(str(f))
    assert (sc.name, sc.seed, sc.start[0], sc.start[1]) == ("mine", 7, 1.9, 4.3)
    assert len(sc.obstacles) == 7


@pytest.mark.parametrize(("text", "needle"), [
    ('base = "nowhere.toml"\n', "nowhere.toml: file: not found"),
    ('base = 3\n', "base: must be a file name"),
    ('base = "self.toml"\n', "includes itself"),
])
def test_bad_base_names_the_file_and_field(tmp_path: Path, text: str, needle: str):
    f = tmp_path / "self.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(str(f))
    assert str(exc.value).startswith(f"{f}: base: ") and needle in str(exc.value)
