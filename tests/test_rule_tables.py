"""Table 1 and Table 2 typed by hand from the paper, cell by cell, against the data file
and against the built TSK systems; the membership functions form a partition of unity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.fuzzy import build_oac_system, build_ttc_system, load_rule_tables

# Table 1, first rule set: ("distance", "angle") -> ("linear velocity", "angular velocity").
TABLE1_DISTANCE_ANGLE = {
    ("N", "BL"): ("Z", "HP"), ("N", "FL"): ("S", "Z"), ("N", "F"): ("S", "Z"),
    ("N", "FR"): ("S", "Z"), ("N", "BR"): ("Z", "HN"),
    ("M", "BL"): ("Z", "FP"), ("M", "FL"): ("M", "HP"), ("M", "F"): ("M", "Z"),
    ("M", "FR"): ("M", "HN"), ("M", "BR"): ("Z", "FN"),
    ("F", "BL"): ("Z", "FP"), ("F", "FL"): ("L", "HP"), ("F", "F"): ("L", "Z"),
    ("F", "FR"): ("L", "HN"), ("F", "BR"): ("Z", "FN"),
}
# Table 1, second rule set: distance VC x "orientation difference".
TABLE1_DISTANCE_ORIENTATION = {
    ("VC", "LN"): ("Z", "HN"), ("VC", "MN"): ("Z", "HN"), ("VC", "S"): ("Z", "Z"),
    ("VC", "MP"): ("Z", "HP"), ("VC", "LP"): ("Z", "HP"),
}
# Table 2: distance N x "obstacle viewing angle" -> "angular velocity correction".
TABLE2 = {
    ("N", "BR"): "SP", ("N", "R"): "HP", ("N", "FR"): "FP",
    ("N", "FL"): "FN", ("N", "L"): "HN", ("N", "BL"): "SN",
}


def _cells(block: dict) -> dict[tuple[str, str], str]:
    """{(row, column): cell} of a raw TOML rule block."""
    out = {}
    for row, cells in block.items():
        if row == "columns":
            continue
        assert len(cells) == len(block["columns"]), f"row {row} has a wrong number of cells"
        for col, cell in zip(block["columns"], cells):
            assert (row, col) not in out
            out[(row, col)] = cell
    return out


@pytest.fixture(scope="module")
def raw():
    return load_rule_tables()


def _crisp(table: dict) -> dict[str, float]:
    return {k: float(v) for k, v in table.items() if k != "quantity"}


def test_table1_distance_angle_in_data_file(raw):
    cells = _cells(raw["ttc"]["rules"]["distance_angle"])
    assert {k: tuple(v.split("/")) for k, v in cells.items()} == TABLE1_DISTANCE_ANGLE


def test_table1_distance_orientation_in_data_file(raw):
    cells = _cells(raw["ttc"]["rules"]["distance_orientation"])
    assert {k: tuple(v.split("/")) for k, v in cells.items()} == TABLE1_DISTANCE_ORIENTATION


def test_table2_in_data_file(raw):
    assert _cells(raw["oac"]["rules"]["distance_angle"]) == TABLE2
    assert raw["oac"]["rules"]["silent"]["consequent"] == "Z"


def test_consequent_values_are_ordered_and_normalised(raw):
    v = _crisp(raw["ttc"]["consequents"]["v"])
    w = _crisp(raw["ttc"]["consequents"]["w"])
    dw = _crisp(raw["oac"]["consequents"]["dw"])
    # "linear velocity, normalized on [0,1]", "angular velocity, normalized on [-1,+1]".
    assert v["Z"] == 0.0 and v["L"] == 1.0 and 0.0 < v["S"] < v["M"] < v["L"]
    assert w["FN"] == -1.0 and w["Z"] == 0.0 and w["FP"] == 1.0
    assert w["FN"] < w["HN"] < w["Z"] < w["HP"] < w["FP"] and w["HN"] == -w["HP"]
    assert dw["Z"] == 0.0 and dw["FP"] == 1.0 and dw["FN"] == -1.0
    for s in ("S", "H", "F"):
        assert dw[s + "N"] == -dw[s + "P"]
    # "Avoiding action is the strongest when the obstacle is straight ahead".
    assert 0.0 < dw["SP"] < dw["HP"] < dw["FP"]


def test_ttc_system_rules_cell_by_cell(raw):
    v = _crisp(raw["ttc"]["consequents"]["v"])
    w = _crisp(raw["ttc"]["consequents"]["w"])
    expected = {}
    for (row, col), (lv, lw) in TABLE1_DISTANCE_ANGLE.items():
        expected[(("distance", row), ("angle", col))] = (v[lv], w[lw])
    for (row, col), (lv, lw) in TABLE1_DISTANCE_ORIENTATION.items():
        expected[(("distance", row), ("orientation", col))] = (v[lv], w[lw])
    rules = build_ttc_system().rules
    assert len(rules) == 20
    got = {r.antecedent: r.consequents for r in rules}
    assert len(got) == 20  # no antecedent twice
    assert got == expected


def test_oac_system_rules_cell_by_cell(raw):
    dw = _crisp(raw["oac"]["consequents"]["dw"])
    expected = {(("distance", row), ("angle", col)): (dw[cell],)
                for (row, col), cell in TABLE2.items()}
    expected[(("distance", "not_N"),)] = (0.0,)
    rules = build_oac_system().rules
    assert len(rules) == 7
    got = {r.antecedent: r.consequents for r in rules}
    assert got == expected


def test_oac_silent_set_is_complement_of_near():
    sets = build_oac_system().sets["distance"]
    for d in np.linspace(-0.1, 2.0, 2001):
        assert sets["not_N"](d) == pytest.approx(1.0 - sets["N"](d), abs=1e-15)


def _peak(f, xs) -> float:
    """A point where f is (almost) 1: a breakpoint or just left/right of it (jumps)."""
    cands = [x + e for x in xs for e in (0.0, -1e-12, 1e-12)]
    return max(cands, key=f)


@pytest.mark.parametrize("table", ["distance_angle", "distance_orientation"])
def test_ttc_single_rule_fires_its_cell(raw, table):
    """At the peak of a row set and a column set, exactly that cell decides the output."""
    fis = build_ttc_system()
    v = _crisp(raw["ttc"]["consequents"]["v"])
    w = _crisp(raw["ttc"]["consequents"]["w"])
    hand = TABLE1_DISTANCE_ANGLE if table == "distance_angle" else TABLE1_DISTANCE_ORIENTATION
    second = "angle" if table == "distance_angle" else "orientation"
    other = "orientation" if second == "angle" else "angle"
    for (row, col), (lv, lw) in hand.items():
        fd, fc = fis.sets["distance"][row], fis.sets[second][col]
        d, a = _peak(fd, fd.xs), _peak(fc, fc.xs)
        assert fd(d) == pytest.approx(1.0, abs=1e-9) and fc(a) == pytest.approx(1.0, abs=1e-9)
        out = fis.evaluate({"distance": d, second: a, other: 0.3})
        assert out == pytest.approx((v[lv], w[lw]), abs=1e-9), (row, col)


def test_oac_single_rule_fires_its_cell(raw):
    fis = build_oac_system()
    dw = _crisp(raw["oac"]["consequents"]["dw"])
    for (_, col), cell in TABLE2.items():
        fc = fis.sets["angle"][col]
        a = _peak(fc, fc.xs)
        assert fc(a) == pytest.approx(1.0, abs=1e-9)
        assert fis.evaluate({"distance": 0.0, "angle": a}) == pytest.approx((dw[cell],),
                                                                            abs=1e-9), col


GRIDS = {
    "distance": np.concatenate([np.linspace(0.0, 3.0, 30001), [10.0, 1.0e6]]),
    "angle": np.linspace(-math.pi, math.pi, 36001)[:-1],
    "orientation": np.linspace(-math.pi, math.pi, 36001)[:-1],
}


@pytest.mark.parametrize("which", ["ttc", "oac"])
def test_each_input_is_a_partition_of_unity(which):
    fis = build_ttc_system() if which == "ttc" else build_oac_system()
    assert set(fis.sets) == ({"distance", "angle", "orientation"} if which == "ttc"
                             else {"distance", "angle"})
    for var, group in fis.sets.items():
        for x in GRIDS[var]:
            mus = [f(x) for f in group.values()]
            assert all(0.0 <= m <= 1.0 for m in mus), (which, var, x, mus)
            assert sum(mus) == pytest.approx(1.0, abs=1e-12), (which, var, x, mus)


def test_expected_set_names(raw):
    names = {(c, v): {k for k, s in g.items() if isinstance(s, dict)}
             for c in ("ttc", "oac") for v, g in raw[c]["sets"].items()}
    assert names == {
        ("ttc", "distance"): {"VC", "N", "M", "F"},
        ("ttc", "angle"): {"BL", "FL", "F", "FR", "BR"},
        ("ttc", "orientation"): {"LN", "MN", "S", "MP", "LP"},
        ("oac", "distance"): {"N"},
        ("oac", "angle"): {"BR", "R", "FR", "FL", "L", "BL"},
    }


def test_every_set_has_a_reason_and_points(raw):
    n = 0
    for ctrl in ("ttc", "oac"):
        for var, group in raw[ctrl]["sets"].items():
            assert group.get("unit") in ("m", "deg"), (ctrl, var)
            for name, spec in group.items():
                if not isinstance(spec, dict):
                    continue
                n += 1
                why = spec.get("why")
                assert isinstance(why, str) and why.strip(), (ctrl, var, name)
                # a reason, not just the set's label: "label: because ..." of some length
                label, _, reason = why.partition(":")
                assert reason and len(reason.split()) >= 5, (ctrl, var, name, why)
                pts = spec["points"]
                assert len(pts) >= 2 and all(len(p) == 2 for p in pts)
                assert all(0.0 <= p[1] <= 1.0 for p in pts)
                assert all(b[0] >= a[0] for a, b in zip(pts, pts[1:]))
    assert n == 4 + 5 + 5 + 1 + 6
