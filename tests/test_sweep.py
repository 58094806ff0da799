"""`python -m testbench.sweep`: grid files, the crash-safe pool, resume, Dask, statistics."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from testbench.experiments.stats import mean_ci, wilson
from testbench.parallel.local_pool import LocalPool
from testbench.sweep.grid import GridError, load_grid

from . import sweep_tasks

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_I = (ROOT / "testbench" / "scenarios" / "scenario_I.toml").as_posix()
VOLATILE = ["wall_s", "host", "attempts"]  # where and how long: not part of the result


def _grid(tmp_path: Path, body: str, name: str = "grid.toml") -> Path:
    p = tmp_path / name
    p.write_text(body)
    return p


SMALL = """
[sweep]
scenarios = ["I"]
controllers = ["pi", "flc"]
seeds = { first = 1, count = 2 }
[axes]
"pi.Ti" = [0.5, 1.0]
"""


def _sweep(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "testbench.sweep", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=600, **kw)


def _table(out: Path):
    return pq.read_table(out / "runs.parquet").drop_columns(VOLATILE)


# ---- statistics: values by hand ------------------------------------------------------------

def test_wilson_interval_by_hand():
    # k = 0 of n = 10: centre z^2/(2n) / (1 + z^2/n), upper = z^2 / (n + z^2)
    z2 = 1.959963984540054 ** 2
    est = wilson(0, 10)
    assert est.value == 0.0 and est.low == 0.0
    assert est.high == pytest.approx(z2 / (10 + z2), rel=1e-12)
    # k = 5 of n = 10: symmetric about 0.5, half width z sqrt(0.025 + z^2/400)/(1 + z^2/10)
    est = wilson(5, 10)
    half = math.sqrt(z2) * math.sqrt(0.025 + z2 / 400) / (1 + z2 / 10)
    assert (est.low, est.high) == pytest.approx((0.5 - half, 0.5 + half), rel=1e-12)
    with pytest.raises(ValueError):
        wilson(3, 2)


def test_mean_interval_by_hand():
    est = mean_ci([1.0, 2.0, 3.0])  # mean 2, s = 1
    t975 = 0.95 / math.sqrt(2 * 0.975 * 0.025)  # Student t, 2 dof: (2p - 1)/sqrt(2p(1 - p))
    assert est.value == 2.0 and est.std == pytest.approx(1.0)
    assert est.high - 2.0 == pytest.approx(t975 / math.sqrt(3), rel=1e-12)
    assert 2.0 - est.low == pytest.approx(t975 / math.sqrt(3), rel=1e-12)
    one = mean_ci([5.0])
    assert one.value == 5.0 and math.isinf(one.high)


# ---- the local pool: a dying worker costs only its task ------------------------------------

def test_pool_retries_a_killed_task_once_in_a_fresh_process(tmp_path):
    # every task kills its worker the first time (its own marker file), then succeeds
    out = {o.index: o for o in LocalPool(2).map_unordered(
        sweep_tasks.die_once, [(i, (str(tmp_path / f"m{i}"), i)) for i in range(4)])}
    assert sorted(out) == [0, 1, 2, 3]
    assert all(o.ok and o.value == 10 * i and o.attempts == 2 for i, o in out.items())
    first_pids = {int((tmp_path / f"m{i}").read_text()) for i in range(4)}
    assert len(first_pids) >= 2  # the first attempts ran in different (now dead) workers


def test_pool_reports_a_task_whose_worker_dies_twice():
    out = list(LocalPool(2).map_unordered(sweep_tasks.always_die, [(0, None)]))
    assert len(out) == 1 and not out[0].ok and out[0].attempts == 2
    assert "killed by SIGKILL on every attempt (2)" in out[0].error


def test_pool_passes_on_a_task_exception_without_retrying():
    out = list(LocalPool(1).map_unordered(sweep_tasks.fail, [(0, 7)]))
    assert out[0].attempts == 1 and out[0].error == "ValueError: no result for 7"


def test_pool_returns_every_value():
    out = LocalPool(2).map_unordered(sweep_tasks.square, ((i, i) for i in range(20)))
    assert sorted((o.index, o.value) for o in out) == [(i, i * i) for i in range(20)]


# ---- grid files ------------------------------------------------------------------------------

def test_grid_product_skips_axes_a_controller_does_not_have(tmp_path):
    grid = load_grid(_grid(tmp_path, SMALL))
    runs = list(grid.runs())
    # PI: 2 Ti x 2 seeds; FLC: no Ti, 2 seeds
    assert len(runs) == grid.size() == 6
    assert [(r.controller, dict(r.axes)["pi.Ti"], r.seed) for r in runs] == [
        ("pi", 0.5, 1), ("pi", 0.5, 2), ("pi", 1.0, 1), ("pi", 1.0, 2),
        ("flc", None, 1), ("flc", None, 2)]
    assert len({r.run_id for r in runs}) == 6


@pytest.mark.parametrize("body, field", [
    (SMALL.replace('"pi.Ti"', '"pi.Tx"'), 'axes."pi.Tx"'),
    (SMALL.replace('"pi.Ti"', '"nope.Ti"'), 'axes."nope.Ti"'),
    (SMALL.replace("[0.5, 1.0]", "[]"), 'axes."pi.Ti"'),
    (SMALL.replace("[0.5, 1.0]", '[0.5, "fast"]'), 'axes."pi.Ti"'),
    (SMALL.replace("[0.5, 1.0]", "[0.5, -1.0]"), 'axes."pi.Ti"'),
    (SMALL.replace('["pi", "flc"]', '["pid"]'), "sweep.controllers"),
    (SMALL.replace("count = 2", "count = 0"), "sweep.seeds"),
    (SMALL.replace('["I"]', '["IV"]'), "sweep.scenarios"),
    (SMALL + "[extra]\n", "extra"),
    (SMALL.replace("[sweep]", "[sweep]\nwhat = 1"), "sweep.what"),
])
def test_bad_grid_is_one_line_naming_file_and_field(tmp_path, body, field):
    path = _grid(tmp_path, body)
    with pytest.raises(GridError) as err:
        load_grid(path)
    assert str(err.value).startswith(f"{path}: {field}: ")
    res = _sweep(str(path), "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.count("\n") == 1 and field in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o" / "runs").exists()


def test_unwritable_out_is_bad_input(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    res = _sweep(str(_grid(tmp_path, SMALL)), "--out", str(blocker / "sub"))
    assert res.returncode == 2 and "--out" in res.stderr and res.stderr.count("\n") == 1


def test_run_with_unwritable_out_is_bad_input(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    res = subprocess.run([sys.executable, "-m", "testbench.run", "--engine", "direct",
                          "--scenario", "I", "--controller", "pi", "--out", str(blocker / "o")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and res.stderr.startswith("error: --out ")
    assert "Traceback" not in res.stderr


# ---- whole sweeps ----------------------------------------------------------------------------

SEEDS8 = """
[sweep]
scenarios = ["I"]
controllers = ["pi"]
seeds = { first = 1, count = 8 }
"""


def test_sweep_rows_summary_and_figures(tmp_path):
    res = _sweep(str(_grid(tmp_path, SMALL)), "--out", str(tmp_path / "o"), "--jobs", "2")
    assert res.returncode == 0, res.stderr
    rows = pq.read_table(tmp_path / "o" / "runs.parquet").to_pylist()
    assert [r["index"] for r in rows] == list(range(6))
    assert all(r["status"] == "ok" and r["rmse_cm"] > 0 for r in rows)
    # the summary's mean is the mean of the rows (recomputed here)
    cells = (tmp_path / "o" / "summary.csv").read_text().splitlines()
    header = cells[0].split(",")
    first = dict(zip(header, cells[1].split(",")))
    mine = [r["rmse_cm"] for r in rows if r["controller"] == "pi" and r["pi.Ti"] == 0.5]
    assert float(first["rmse_cm_mean"]) == pytest.approx(sum(mine) / 2, rel=1e-12)
    assert (tmp_path / "o" / "figures" / "sweep_rmse_cm_distribution.png").stat().st_size > 0
    assert "## Scenario I, PI" in (tmp_path / "o" / "summary.md").read_text()
    again = _sweep(str(_grid(tmp_path, SMALL)), "--out", str(tmp_path / "o"))
    assert again.returncode == 2 and "--resume" in again.stderr


def _workers(pid: int) -> list:
    import psutil

    return [c for c in psutil.Process(pid).children(recursive=True)
            if "spawn_main" in " ".join(c.cmdline()) and "resource_tracker" not in
            " ".join(c.cmdline())]


def _wait_parts(out: Path, n: int, proc: subprocess.Popen, limit_s: float = 120) -> None:
    t0 = time.monotonic()
    while len(list((out / "runs").glob("*.parquet"))) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < limit_s, "sweep made no progress"
        time.sleep(0.02)


def test_killing_a_worker_costs_nothing_but_a_retry(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "testbench.sweep",
                             str(_grid(tmp_path, SEEDS8)), "--out", str(out), "--jobs", "2",
                             "--no-figures"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_parts(out, 2, proc)
    victim = _workers(proc.pid)[0]
    victim.kill()
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr
    rows = pq.read_table(out / "runs.parquet").to_pylist()
    assert sorted(r["seed"] for r in rows) == list(range(1, 9))
    assert all(r["status"] == "ok" for r in rows)
    assert [r["attempts"] for r in rows].count(2) == 1  # the killed run, retried


def test_kill_the_sweep_then_resume_equals_one_uninterrupted_sweep(tmp_path):
    grid = _grid(tmp_path, SEEDS8)
    whole = _sweep(str(grid), "--out", str(tmp_path / "whole"), "--jobs", "2", "--no-figures")
    assert whole.returncode == 0, whole.stderr
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "testbench.sweep", str(grid), "--out",
                             str(out), "--jobs", "1", "--no-figures"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    _wait_parts(out, 3, proc)
    os.killpg(proc.pid, signal.SIGKILL)  # the coordinator and its workers, as kill -9 would
    proc.wait()
    assert not (out / "runs.parquet").exists()
    done = len(list((out / "runs").glob("*.parquet")))
    assert 3 <= done < 8
    res = _sweep(str(grid), "--out", str(out), "--resume", "--jobs", "2", "--no-figures")
    assert res.returncode == 0, res.stderr
    assert f"{8 - done} run(s) now, 8 in all" in res.stdout
    assert _table(out).equals(_table(tmp_path / "whole"))


def test_resume_refuses_another_grid(tmp_path):
    out = tmp_path / "o"
    assert _sweep(str(_grid(tmp_path, SMALL)), "--out", str(out), "--no-figures").returncode == 0
    other = _grid(tmp_path, SMALL.replace("count = 2", "count = 3"), "other.toml")
    res = _sweep(str(other), "--out", str(out), "--resume")
    assert res.returncode == 2 and "different sweep" in res.stderr


def test_dask_local_cluster_gives_the_table_of_the_process_pool(tmp_path):
    grid = _grid(tmp_path, SMALL)
    pool = _sweep(str(grid), "--out", str(tmp_path / "pool"), "--jobs", "2", "--no-figures")
    dask = _sweep(str(grid), "--out", str(tmp_path / "dask"), "--dask-local", "2",
                  "--no-figures")
    assert pool.returncode == 0 and dask.returncode == 0, dask.stderr
    assert _table(tmp_path / "dask").equals(_table(tmp_path / "pool"))
    meta = json.loads((tmp_path / "dask" / "sweep.json").read_text())
    assert meta["executor"] == "DaskPool" and meta["address"].startswith("tcp://127.0.0.1:")


def test_run_seeds_loses_nothing_when_a_worker_dies(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "testbench.run", "--engine", "direct",
                             "--scenario", "I", "--controller", "pi", "--seeds", "8",
                             "--jobs", "2", "--no-figures", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while len(list((out / "timeseries").glob("*.csv"))) < 2:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < 120
        time.sleep(0.02)
    _workers(proc.pid)[0].kill()
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr
    record = json.loads((out / "summary.json").read_text())[0]
    assert record["seeds"] == list(range(1, 9)) and record["verdict"] == "pass"
    assert all("error" not in r for r in record["runs"])
    assert len(list((out / "timeseries").glob("*_seed*.csv"))) == 8
