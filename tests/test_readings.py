"""The switches of docs/readings.md: each reading's equation by hand, the wiring, and every
switch reachable by --set in the direct engine and through the FMUs with equal results."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.fuzzy_ttc import FlcParams, FuzzyTtc, flc_inputs
from controllers.pi_ttc import PiParams, PiTtc
from plant.saturation import Saturation, SaturationParams, keep_difference
from testbench.cosim.master import FmpyMaster
from testbench.cosim.ssd import read_system_structure
from testbench.loop import wiring
from testbench.loop.direct import simulate
from testbench.loop.ssp_export import write_ssd
from testbench.loop.system import SettingError, build_system
from testbench.scenarios.loader import load_scenario

from .fmu_support import built_fmus


def test_heading_time_base_divides_the_heading_error():
    # reference ahead along x at 1 m, robot at the origin heading 0.3 rad: e > d, so
    # phi_z = atan2(v_zy, v_zx) = 0 (v* = 0, e along x) and Delta phi = -0.3 / time base
    u = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3)
    for base, t_h in ((0.0, 0.01), (0.2, 0.2), (1.0, 1.0)):
        p = PiParams(dphi_time_s=base)
        w_l, w_d = PiTtc(p).outputs(0.0, u)
        speed = p.Kp * (1.0 - p.d0) / 1.0 * 1.0  # |v_z| = Kp (e - d)/e * e, d = d0 at v* = 0
        assert (w_l, w_d) == pytest.approx((p.a_v * speed + p.a_phi * 0.3 / t_h,
                                            p.a_v * speed - p.a_phi * 0.3 / t_h), rel=1e-12)


@pytest.mark.parametrize("w, expected", [
    ((20.0, 10.0), (15.0, 5.0)),     # mean 15 -> 10 to keep the difference -10
    ((16.0, 18.0), (13.0, 15.0)),    # mean 17 -> 14 keeps +2
    ((30.0, -30.0), (15.0, -15.0)),  # the difference alone exceeds 2 w_max: pure turn
    ((-20.0, -18.0), (-15.0, -13.0)),  # mean -19 -> -14, half +1
    ((3.0, -4.0), (3.0, -4.0)),      # inside the limit: untouched
])
def test_keep_difference_by_hand(w, expected):
    assert Saturation(SaturationParams(mode="keep_difference")).outputs(0.0, w) == \
        pytest.approx(expected, abs=1e-12)
    clipped = Saturation(SaturationParams()).outputs(0.0, w)
    assert clipped == tuple(min(max(x, -15.0), 15.0) for x in w)


def test_saturation_mode_is_checked():
    with pytest.raises(ValueError, match="SaturationParams.mode = 'soft'") as err:
        Saturation(SaturationParams(mode="soft"))
    assert str(err.value).endswith("expected one of clip, keep_difference")


def test_keep_difference_leaves_commands_within_the_limit_alone():
    # the function itself: inside the limit nothing changes (mean and half both fit)
    assert keep_difference(3.0, 4.0, 15.0) == (3.0, 4.0)
    assert keep_difference(-7.5, 2.5, 15.0) == (-7.5, 2.5)
    # the block: a command exactly at the limit passes unchanged, bit for bit (recombining
    # mean and half difference would round: (15 + w)/2 - (w - 15)/2 != 15 for this w)
    w = -2.0922811976061393
    sat = Saturation(SaturationParams(mode="keep_difference"))
    assert sat.outputs(0.0, (15.0, w)) == (15.0, w)
    assert sat.outputs(0.0, (w, -15.0)) == (w, -15.0)


def test_flc_inputs_default_scale_is_one():
    u = (0.3, 0.4, 0.1, 0.0, 0.0, 0.2)
    assert flc_inputs(u)["distance"] == 0.5  # hypot(0.3, 0.4), unscaled
    assert flc_inputs(u, 2.0)["distance"] == 0.25


def test_distance_scale_scales_the_distance_sets():
    # the FLC with scale s at distance d answers as the unscaled FLC at d / s
    for s in (0.5, 2.0):
        for d in (0.03, 0.12, 0.35, 0.9):
            scaled = FuzzyTtc(FlcParams(distance_scale=s)).outputs(
                0.0, (d, 0.0, 0.1, 0.0, 0.0, 0.2))
            plain = FuzzyTtc(FlcParams()).outputs(0.0, (d / s, 0.0, 0.1, 0.0, 0.0, 0.2))
            assert scaled == pytest.approx(plain, rel=1e-12, abs=1e-12)


def test_wiring_chains():
    assert wiring.chain({}) == ["ttc", "cc", "filter", "sat", "plant"]
    assert wiring.chain({"filter": "ttc"}) == ["ttc", "filter", "cc", "sat", "plant"]
    assert wiring.chain({"saturation": "ttc"}) == ["ttc", "sat", "cc", "filter", "plant"]
    assert wiring.chain({"filter": "ttc", "saturation": "ttc"}) == \
        ["ttc", "filter", "sat", "cc", "plant"]
    assert ("sat", "wL_s", "cc", "wLt") in wiring.chain_connections({"saturation": "ttc"})


def test_default_wiring_is_todays_connections():
    system = build_system(load_scenario("I"), "pi")
    assert ("cc", "wL", "filter", "wL") in system.connections
    assert ("sat", "wD_s", "plant", "wD") in system.connections
    alt = build_system(load_scenario("I"), "pi", settings={"loop.filter": "ttc"})
    assert ("ttc", "wLt", "filter", "wL") in alt.connections
    assert ("filter", "wL_f", "cc", "wLt") in alt.connections
    assert ("cc", "wL", "sat", "wL") in alt.connections
    assert len(alt.connections) == len(system.connections)


def test_loop_ts_sets_the_step_and_the_pi_sampling_time():
    system = build_system(load_scenario("I"), "pi", settings={"loop.ts": 0.005})
    assert system.scenario.ts == 0.005 and system.scenario.steps == 7000
    assert system.component("ttc").params.T_s == 0.005
    with pytest.raises(SettingError, match="whole number"):
        build_system(load_scenario("I"), "pi", settings={"loop.ts": 0.03})
    with pytest.raises(SettingError, match="choose after_cc or ttc"):
        build_system(load_scenario("I"), "pi", settings={"loop.filter": "before"})


SWITCHES = [("pi", "I", {"pi.dphi_time_s": 1.0}), ("pi", "I", {"pi.a_v": 16.67}),
            ("pi", "II", {"loop.saturation": "ttc"}), ("pi", "II", {"sat.mode": "keep_difference"}),
            ("flc", "II", {"loop.filter": "ttc"}), ("flc", "I", {"loop.ts": 0.02}),
            ("flc", "I", {"flc.distance_scale": 0.5}), ("flc", "II", {"sensor.b": 0.0}),
            ("flc", "II-mild", {})]


@pytest.mark.slow
@pytest.mark.parametrize("controller, scenario, settings", SWITCHES,
                         ids=[f"{c}-{s}-{'-'.join(k) or 'file'}" for c, s, k in SWITCHES])
def test_every_switch_reaches_the_fmus_with_equal_results(tmp_path, controller, scenario,
                                                          settings):
    fmu_dir = built_fmus()["PiTtc"].parent
    name = scenario if scenario != "II-mild" else str(
        load_scenario("II").path).replace("scenario_II.toml", "scenario_II_mild.toml")
    system = build_system(load_scenario(name), controller, 1, settings)
    direct = simulate(system)
    fmi = FmpyMaster(read_system_structure(write_ssd(system, fmu_dir, tmp_path / "s.ssd"))).run()
    for name in direct.names:
        np.testing.assert_array_equal(fmi[name], direct[name], err_msg=name)
    default = simulate(build_system(load_scenario("I" if scenario == "I" else "II"),
                                    controller, 1))
    assert direct["plant.x"][-1] != default["plant.x"][-1]  # the switch changed the run
