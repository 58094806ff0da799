"""The project's TSK engine against simpful, an independent Sugeno implementation.

simpful's Sugeno inference (simpful.py, FuzzySystem.mediate) is sum(w_i c_i) / sum(w_i) over
the rules of an output, the same normalised weighted average as zero-order TSK; its default
AND is min, so the systems here are built with operators=["AND_PRODUCT"] (x * y), the
product AND of controllers/fuzzy.py. Membership functions are simpful's own Triangular_MF
and Trapezoidal_MF built from the data file's breakpoints; the two sets with a jump at
0 deg (OAC FR, FL) are simpful point-based sets, and no input is sampled within 1e-6 of it.
The OAC's silent rule is written with simpful's NOT: "IF NOT (distance IS N) THEN dw IS Z".
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import warnings

import numpy as np
import pytest

from controllers.fuzzy import build_oac_system, build_ttc_system, load_rule_tables
from controllers.fuzzy_ttc import FuzzyTtc
from controllers.oac import Oac

os.environ.setdefault("MPLBACKEND", "Agg")  # simpful imports matplotlib.pyplot
with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
    warnings.simplefilter("ignore")
    import simpful as sf

N_SAMPLES = 400
TOL = 1e-9


def _mf(points: list[list[float]], scale: float, term: str):
    """A simpful fuzzy set with the same breakpoints (x scaled to rad for degrees)."""
    xs = [p[0] * scale for p in points]
    mus = [p[1] for p in points]
    if mus == [1.0, 0.0]:  # left shoulder
        fn = sf.Trapezoidal_MF(xs[0], xs[0], xs[0], xs[1])
    elif mus == [0.0, 1.0]:  # right shoulder
        fn = sf.Trapezoidal_MF(xs[0], xs[1], xs[1], xs[1])
    elif mus == [0.0, 1.0, 0.0] and xs[0] < xs[1] < xs[2]:
        fn = sf.Triangular_MF(xs[0], xs[1], xs[2])
    else:  # a jump: simpful's polygonal set
        return sf.FuzzySet(points=[[x, m] for x, m in zip(xs, mus)], term=term)
    return sf.FuzzySet(function=fn, term=term)


def _variables(fs, sets: dict) -> None:
    for var, group in sets.items():
        scale = math.pi / 180.0 if group.get("unit") == "deg" else 1.0
        fsl = [_mf(spec["points"], scale, name)
               for name, spec in group.items() if isinstance(spec, dict)]
        fs.add_linguistic_variable(var, sf.LinguisticVariable(fsl, concept=var))


def _crisp(fs, out: str, table: dict) -> None:
    for k, v in table.items():
        if k != "quantity":
            fs.set_crisp_output_value(f"{out}_{k}", float(v))


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        return fn(*args, **kw)


@pytest.fixture(scope="module")
def simpful_ttc():
    spec = load_rule_tables()["ttc"]
    fs = _quiet(sf.FuzzySystem, operators=["AND_PRODUCT"], show_banner=False, verbose=False)
    _variables(fs, spec["sets"])
    _crisp(fs, "v", spec["consequents"]["v"])
    _crisp(fs, "w", spec["consequents"]["w"])
    rules = []
    for table, second in (("distance_angle", "angle"), ("distance_orientation", "orientation")):
        block = spec["rules"][table]
        for row, cells in block.items():
            if row == "columns":
                continue
            for col, cell in zip(block["columns"], cells):
                v, w = cell.split("/")
                ant = f"IF (distance IS {row}) AND ({second} IS {col})"
                rules += [f"{ant} THEN (v IS v_{v})", f"{ant} THEN (w IS w_{w})"]
    assert len(rules) == 40
    _quiet(fs.add_rules, rules)
    return fs


@pytest.fixture(scope="module")
def simpful_oac():
    spec = load_rule_tables()["oac"]
    fs = _quiet(sf.FuzzySystem, operators=["AND_PRODUCT"], show_banner=False, verbose=False)
    _variables(fs, spec["sets"])
    _crisp(fs, "dw", spec["consequents"]["dw"])
    block = spec["rules"]["distance_angle"]
    rules = [f"IF (distance IS {row}) AND (angle IS {col}) THEN (dw IS dw_{cell})"
             for row, cells in block.items() if row != "columns"
             for col, cell in zip(block["columns"], cells)]
    rules.append(f"IF NOT (distance IS N) THEN (dw IS dw_{spec['rules']['silent']['consequent']})")
    assert len(rules) == 7
    _quiet(fs.add_rules, rules)
    return fs


def _infer(fs, values: dict[str, float], outputs: list[str]) -> tuple[float, ...]:
    for k, v in values.items():
        fs.set_variable(k, float(v))
    res = _quiet(fs.Sugeno_inference, outputs, ignore_warnings=True)
    return tuple(float(res[o]) for o in outputs)


def test_simpful_uses_product_and(simpful_ttc):
    """Guard on the reference itself: a hand-computed case where min-AND and product-AND
    give different normalised averages."""
    # distance 0.15: N = 0.75, M = 0.25; angle 0: F = 1. Product: v = (0.75 S + 0.25 M) / 1.
    v, _ = _infer(simpful_ttc, {"distance": 0.15, "angle": 0.0, "orientation": 0.0}, ["v", "w"])
    assert v == pytest.approx(0.75 * 0.25 + 0.25 * 0.5, abs=1e-12)
    # distance 0.15, angle 22.5 deg (F = FL = 0.5): weights 0.375, 0.375, 0.125, 0.125;
    # min-AND would give 0.5, 0.5, 0.25, 0.25 -> w = (0.25 * 0.5 + ...)/1.5, different.
    _, w = _infer(simpful_ttc, {"distance": 0.15, "angle": math.radians(22.5),
                                "orientation": 0.0}, ["v", "w"])
    assert w == pytest.approx(0.125 * 0.5, abs=1e-12)


def test_ttc_engine_matches_simpful(simpful_ttc):
    rng = np.random.default_rng(20240601)
    ours = build_ttc_system()
    d = rng.uniform(0.0, 1.0, N_SAMPLES)
    a = rng.uniform(-math.pi, math.pi, N_SAMPLES)
    o = rng.uniform(-math.pi, math.pi, N_SAMPLES)
    d[:20] = rng.uniform(0.0, 0.1, 20)  # the VC region, where the second rule set acts
    worst = 0.0
    for x in zip(d, a, o):
        values = dict(zip(("distance", "angle", "orientation"), map(float, x)))
        ref = _infer(simpful_ttc, values, ["v", "w"])
        got = ours.evaluate(values)
        worst = max(worst, *(abs(g - r) for g, r in zip(got, ref)))
    assert worst <= TOL


def _away_from_jump(rng, n: int) -> np.ndarray:
    a = rng.uniform(-math.pi, math.pi, n)
    return np.where(np.abs(a) < 1e-6, 1e-3, a)


def test_oac_engine_matches_simpful(simpful_oac):
    rng = np.random.default_rng(7)
    ours = build_oac_system()
    d = rng.uniform(0.0, 0.7, N_SAMPLES)
    d[:10] = rng.uniform(1.0, 100.0, 10)
    a = _away_from_jump(rng, N_SAMPLES)
    worst = 0.0
    for x in zip(d, a):
        values = {"distance": float(x[0]), "angle": float(x[1])}
        (ref,) = _infer(simpful_oac, values, ["dw"])
        (got,) = ours.evaluate(values)
        worst = max(worst, abs(got - ref))
    assert worst <= TOL


def _wrap(a: float) -> float:
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    return (a + 2.0 * math.pi if a < 0.0 else a) - math.pi


def test_fuzzy_ttc_block_matches_simpful_with_eq5(simpful_ttc):
    """The whole block: inputs from poses (computed here), simpful, then eq. 5."""
    rng = np.random.default_rng(3)
    block = FuzzyTtc()
    worst = 0.0
    for _ in range(200):
        x, y = rng.uniform(-2.0, 2.0, 2)
        phi = rng.uniform(-3.0 * math.pi, 3.0 * math.pi)
        dist = rng.uniform(0.0, 0.8)
        bearing = rng.uniform(-math.pi, math.pi)
        x_ref, y_ref = x + dist * math.cos(bearing), y + dist * math.sin(bearing)
        phi_ref = rng.uniform(-math.pi, math.pi)
        values = {"distance": math.hypot(x_ref - x, y_ref - y),
                  "angle": _wrap(math.atan2(y_ref - y, x_ref - x) - phi),
                  "orientation": _wrap(phi_ref - phi)}
        v, w = _infer(simpful_ttc, values, ["v", "w"])
        expected = (15.0 * v - 15.0 * w, 15.0 * v + 15.0 * w)
        got = block.outputs(0.0, (x_ref, y_ref, phi_ref, x, y, phi))
        worst = max(worst, *(abs(g - e) for g, e in zip(got, expected)))
    assert worst <= 15.0 * TOL


def test_oac_block_matches_simpful_with_eq6(simpful_oac):
    rng = np.random.default_rng(11)
    block = Oac()
    d = rng.uniform(-0.05, 0.6, 200)
    a = _away_from_jump(rng, 200) + 2.0 * math.pi * rng.integers(-2, 3, 200)
    worst = 0.0
    for di, ai in zip(d, a):
        values = {"distance": float(di), "angle": _wrap(float(ai))}
        (ref,) = _infer(simpful_oac, values, ["dw"])
        (got,) = block.outputs(0.0, (float(di), float(ai)))
        worst = max(worst, abs(got - 13.5 * ref))
    assert worst <= 13.5 * TOL
