"""`python -m testbench.run` with the FMU engines: the contract of DESIGN.md section 5."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from .fmu_support import ROOT, TEST_FMU_DIR, built_fmus

CONTRACT = ("scenario", "controller", "seed", "ts", "steps", "mse_cm2", "rmse_cm",
            "max_error_cm", "min_clearance_m", "collision", "wall_s")


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "testbench.run", "--fmu-dir",
                           str(TEST_FMU_DIR), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def default_run(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    built_fmus()
    out = tmp_path_factory.mktemp("default_run")
    return cli("--out", str(out), cwd=out), out


def test_default_run_has_every_record_field_and_verdict(default_run):
    res, out = default_run
    assert res.returncode == 0, res.stderr
    records = json.loads((out / "summary.json").read_text())
    # "all": the paper's two TTCs and the registered reference (docs/extending.md)
    assert {(r["scenario"], r["controller"]) for r in records} == {
        (s, c) for s in ("I", "II", "III") for c in ("pi", "flc", "kanayama")}
    for r in records:
        assert set(CONTRACT) <= set(r)
        assert r["engine"] == "fmpy" and r["algorithm"] == "gauss-seidel"
        assert r["verdict"] == "pass" and r["guards"]
        assert r["steps"] == 3500 and r["ts"] == 0.01
    by = {(r["scenario"], r["controller"]): r for r in records}
    assert not by[("I", "pi")]["collision"] and not by[("I", "flc")]["collision"]
    assert not by[("II", "flc")]["collision"]
    # known and documented (docs/results.md): the PI's heading term drowns the OAC. A
    # finding, not an error: the claim is NOT REPRODUCED, the guards hold, exit 0
    assert by[("II", "pi")]["collision"]
    c4 = by[("II", "pi")]["claims"][0]
    assert c4["id"] == "C4" and c4["verdict"] == "NOT REPRODUCED"
    assert "NOT REPRODUCED" in res.stdout and "C4" in res.stdout


def test_a_collision_is_never_printed_as_a_pass(default_run):
    res, _ = default_run
    for line in res.stdout.splitlines():
        if "COLLIDES" in line:
            assert "PASS" not in line and "guards" in line


def test_mse_in_summary_is_recomputed_from_the_csv(default_run):
    _, out = default_run
    records = json.loads((out / "summary.json").read_text())
    r = next(x for x in records if x["scenario"] == "II" and x["controller"] == "flc")
    path = out / "timeseries" / "scenario_II_flc_seed1.csv"
    names = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    col = {n: data[:, i] for i, n in enumerate(names)}
    e2 = ((col["vv.x_ref"] - col["plant.x"]) ** 2 + (col["vv.y_ref"] - col["plant.y"]) ** 2)
    assert r["mse_cm2"] == pytest.approx(np.mean(e2) * 1e4, rel=1e-12)


def test_table3_and_figures_exist_and_open(default_run):
    import matplotlib.image as mpimg

    _, out = default_run
    table = (out / "table3.md").read_text()
    for paper in ("26.9", "51.9", "17.6", "22.7"):
        assert paper in table
    assert "FLC/PI" in table and "II/I" in table
    assert "| I | KANAYAMA (reference) | - |" in table
    pngs = sorted((out / "figures").glob("*.png"))
    names = {p.name for p in pngs}
    for sc in ("I", "II", "III"):
        assert f"scenario_{sc}_paths.png" in names
        for c in ("pi", "flc", "kanayama"):
            assert {f"scenario_{sc}_{c}_error.png", f"scenario_{sc}_{c}_wheels.png"} <= names
    for p in pngs:
        img = mpimg.imread(p)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
        assert img[..., :3].std() > 0.01  # not a blank canvas
    assert {p.name for p in (out / "ssp").glob("*.ssp")} >= {"scenario_I_pi.ssp"}


def test_a_parameter_that_breaks_tracking_fails_the_verdict(tmp_path):
    res = cli("--scenario", "I", "--controller", "pi", "--set", "ttc.Kp=0", "--no-figures",
              "--out", str(tmp_path), cwd=tmp_path)
    assert res.returncode == 1
    (r,) = json.loads((tmp_path / "summary.json").read_text())
    assert r["verdict"] == "fail"
    assert any(not c["passed"] and c["name"] == "max_mean_rmse_cm" for c in r["guards"])


def test_missing_fmu_is_one_line_and_exit_2(tmp_path):
    res = subprocess.run([sys.executable, "-m", "testbench.run", "--no-build", "--fmu-dir",
                          str(tmp_path / "empty"), "--out", str(tmp_path)], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "not found" in lines[0] and "Traceback" not in res.stderr


def test_seeds_give_mean_and_standard_deviation(tmp_path):
    res = cli("--scenario", "I", "--controller", "pi", "--engine", "direct", "--seeds", "3",
              "--no-figures", "--out", str(tmp_path), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    (r,) = json.loads((tmp_path / "summary.json").read_text())
    assert r["seeds"] == [1, 2, 3] and len(r["runs"]) == 3
    values = [run["mse_cm2"] for run in r["runs"]]
    assert len(set(values)) == 3  # different noise realisations
    assert r["mse_cm2"] == pytest.approx(sum(values) / 3, rel=1e-12)
    mean = sum(values) / 3
    std = (sum((v - mean) ** 2 for v in values) / 2) ** 0.5
    assert r["mse_cm2_std"] == pytest.approx(std, rel=1e-12)


def test_libcosim_engine_from_the_command_line(tmp_path):
    res = cli("--scenario", "I", "--controller", "flc", "--engine", "libcosim", "--no-figures",
              "--out", str(tmp_path), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    (r,) = json.loads((tmp_path / "summary.json").read_text())
    assert r["engine"] == "libcosim" and r["algorithm"] == "jacobi"
    assert not r["collision"]


def test_same_seed_same_bytes(tmp_path):
    for name in ("a", "b"):
        res = cli("--scenario", "III", "--controller", "flc", "--no-figures", "--out",
                  str(tmp_path / name), cwd=tmp_path)
        assert res.returncode == 0, res.stderr
    csv = "timeseries/scenario_III_flc_seed1.csv"
    assert (tmp_path / "a" / csv).read_bytes() == (tmp_path / "b" / csv).read_bytes()


def test_readme_opens_with_the_two_commands():
    text = (ROOT / "README.md").read_text()
    blocks = [b for b in text.split("```") [1::2]]
    assert "python -m testbench.run" in blocks[0] and "pytest" in blocks[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python -m pytest -q" in blocks[1] and "python -m pytest -q" in ci


def test_malformed_ssd_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.ssd"
    bad.write_text('<?xml version="1.0"?><ssd:SystemStructureDescription '
                   'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
                   'version="1.0" name="x"><ssd:Nonsense/></ssd:SystemStructureDescription>')
    res = cli("--ssd", str(bad), "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "SSP" in lines[0]


def test_scenario_without_obstacles_writes_valid_json(tmp_path):
    f = tmp_path / "empty.toml"
    f.write_text('base = "' + (ROOT / "testbench" / "scenarios" / "scenario_I.toml").as_posix()
                 + '"\nname = "empty"\nt_end = 2.0\nobstacles = []\n')
    res = cli("--scenario", str(f), "--controller", "flc", "--engine", "direct",
              "--no-figures", "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    text = (tmp_path / "o" / "summary.json").read_text()
    assert "Infinity" not in text and "NaN" not in text
    (r,) = json.loads(text)
    assert r["min_clearance_m"] is None and r["collision"] is False


def test_set_that_contradicts_the_scenario_is_refused(tmp_path):
    res = cli("--scenario", "I", "--set", "ttc.T_s=0.02", "--out", str(tmp_path), cwd=tmp_path)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "error: --set ttc.T_s: 0.02 s must equal the scenario's step ts = 0.01 s "
        "(eq. 4 divides by the sampling time)"]


def test_build_from_another_folder_writes_where_asked(tmp_path):
    res = subprocess.run([sys.executable, "-m", "fmus.build", "--out", "here", "Saturation"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "here" / "Saturation.fmu").is_file()
    again = subprocess.run([sys.executable, "-m", "fmus.build", "--out", "here", "Saturation"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert again.stdout.strip() == f"up to date: {Path('here') / 'Saturation.fmu'}"
