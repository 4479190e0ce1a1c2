"""Batches and sweeps (sim/montecarlo.py's tasks, sim/sweep.py, sim/sweep_cli.py): a vehicle's
numbers do not depend on the batch it flew in; the YAML grid expands and validates strictly; the
CSV tables have the documented columns and read back to the same numbers; ``--scheduler``
without dask or with a bad address is a clear exit 2. (The cluster runs: tests/test_distributed.py.)"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np
import pytest

from autopilot.config import ConfigError
from sim import montecarlo_cli, sweep_cli
from sim.distributed import DistributedError, LocalRunner, check_address, connect
from sim.metrics import METRIC_NAMES
from sim.montecarlo import (
    START_COLUMNS,
    MonteCarloConfig,
    MonteCarloResult,
    metric_columns,
    overlay_gains,
    plan_montecarlo,
    run_montecarlo,
)
from sim.study import LAWS
from sim.sweep import (
    claim_columns,
    expand,
    load_sweep,
    parse_sweep,
    point_config,
    run_sweep,
    start_columns,
    summary_columns,
)

REPO = Path(__file__).resolve().parent.parent


def assert_same(a: MonteCarloResult, b: MonteCarloResult) -> None:
    assert a.metrics.keys() == b.metrics.keys()
    for name in a.metrics:
        for key in METRIC_NAMES:
            assert np.array_equal(getattr(a.metrics[name], key), getattr(b.metrics[name], key)), (name, key)


# --- the split ------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_a_vehicles_numbers_do_not_depend_on_its_batch_200_vs_2x100_on_every_law() -> None:
    """No reduction across the vehicle axis in the laws, model or runner: bit for bit equal."""
    base = MonteCarloConfig(vehicles=200, duration=1.5, settle=0.75, laws=LAWS, seed=0)
    whole = run_montecarlo(base)
    assert_same(whole, run_montecarlo(MonteCarloConfig(**{**base.__dict__, "batch": 100})))
    odd = MonteCarloConfig(**{**base.__dict__, "batch": 7, "laws": ("BB+BSMC",), "paths": ("circle",)})
    assert len(plan_montecarlo(odd).tasks) == 29                       # 28 x 7 + 4
    split = run_montecarlo(odd)
    for key in METRIC_NAMES:
        assert np.array_equal(getattr(split.metrics["circle/BB+BSMC"], key),
                              getattr(whole.metrics["circle/BB+BSMC"], key)), key


def test_tasks_cover_the_starts_in_order_and_results_are_assembled_in_order() -> None:
    plan = plan_montecarlo(MonteCarloConfig(vehicles=5, batch=2, duration=0.2, settle=0.1,
                                            paths=("straight",), laws=("CB+SAT", "BB+SMC")))
    assert [(t.run, t.first, t.size) for t in plan.tasks] == [
        ("straight/CB+SAT", 0, 2), ("straight/CB+SAT", 2, 2), ("straight/CB+SAT", 4, 1),
        ("straight/BB+SMC", 0, 2), ("straight/BB+SMC", 2, 2), ("straight/BB+SMC", 4, 1)]
    for t in plan.tasks:
        assert np.array_equal(t.initial_state, plan.initial_states["straight"][t.first:t.first + t.size])
    from sim.montecarlo import fly_batch
    parts = LocalRunner().run(fly_batch, plan.tasks, [t.work for t in plan.tasks])
    # a runner may finish tasks in any order; assemble sorts each run by its first start
    shuffled = plan.assemble(parts)
    assert shuffled.metrics["straight/CB+SAT"].size == 5


def test_noise_is_seeded_per_batch_reproducible_and_differs_from_noiseless() -> None:
    cfg = MonteCarloConfig(vehicles=4, batch=2, duration=0.5, settle=0.25, paths=("circle",),
                           laws=("BB+BSMC",), noise_seed=3)
    a, b = run_montecarlo(cfg), run_montecarlo(cfg)
    assert_same(a, b)
    quiet = run_montecarlo(MonteCarloConfig(**{**cfg.__dict__, "noise_seed": None}))
    assert not np.array_equal(a.metrics["circle/BB+BSMC"].tau_tv_per_s,
                              quiet.metrics["circle/BB+BSMC"].tau_tv_per_s)
    seeds = [t.noise_seed for t in plan_montecarlo(cfg).tasks]
    assert len(set(seeds)) == 2 and None not in seeds                   # one stream per batch


def test_gain_overrides_are_laid_over_the_gains_file() -> None:
    base = {"kinematic": {"k_a": 2.0, "shunting": {"A": [4, 4, 4]}}, "dynamic": {"Gamma": [1, 1, 1]}}
    out = overlay_gains(base, [("kinematic.k_a", 4.0), ("kinematic.shunting.B", [2, 2, 2]),
                               ("dynamic.smc.k", [1, 1, 0.1])])
    assert out == {"kinematic": {"k_a": 4.0, "shunting": {"A": [4, 4, 4], "B": [2, 2, 2]}},
                   "dynamic": {"Gamma": [1, 1, 1], "smc": {"k": [1, 1, 0.1]}}}
    assert base["kinematic"]["k_a"] == 2.0                               # not modified
    plan = plan_montecarlo(MonteCarloConfig(vehicles=1, duration=0.1, paths=("straight",),
                                            laws=("BB+SMC",), gain_overrides=(("kinematic.k_a", 4.0),)))
    assert plan.tasks[0].gains["kinematic"]["k_a"] == 4.0
    bound = plan.jump_bound["straight"]
    assert bound is not None and bound[0] == pytest.approx(0.5 + 4.0 * 2.0, abs=0.1)


# --- the grid -------------------------------------------------------------------------------------------

GRID = {"laws": ["bb+smc", "BB+BSMC"], "paths": ["circle"], "vehicles": 2, "duration": 0.4, "settle": 0.2,
        "seeds": [0, 1], "noise_seeds": [None, 4],
        "grid": {"kinematic.k_a": [1.0, 2.0, 4.0], "dynamic.smc.k": [[2, 2, 0.2], [1, 1, 0.1]]}}


def test_the_grid_expands_to_the_product_in_file_order_then_seeds_then_noise_seeds() -> None:
    spec = parse_sweep(GRID, "grid.yaml")
    points = expand(spec)
    assert len(points) == 3 * 2 * 2 * 2
    assert [p.index for p in points] == list(range(24))
    assert points[0].gains == (("kinematic.k_a", 1.0), ("dynamic.smc.k", [2, 2, 0.2]))
    assert (points[0].seed, points[0].noise_seed) == (0, None)
    assert (points[1].seed, points[1].noise_seed) == (0, 4)                # noise seeds fastest
    assert (points[2].seed, points[2].noise_seed) == (1, None)
    assert points[4].gains[1] == ("dynamic.smc.k", [1, 1, 0.1])            # then the last grid key
    assert points[8].gains[0] == ("kinematic.k_a", 2.0)
    config = point_config(spec, points[5])
    assert config.laws == ("BB+SMC", "BB+BSMC") and config.seed == 0 and config.noise_seed == 4
    assert config.gain_overrides == (("kinematic.k_a", 1.0), ("dynamic.smc.k", [1, 1, 0.1]))
    assert points[5].columns() == {"point": 5, "kinematic.k_a": 1.0, "dynamic.smc.k": "[1, 1, 0.1]",
                                   "seed": 0, "noise_seed": 4}


@pytest.mark.parametrize(("change", "key", "problem"), [
    ({"colour": "red"}, "colour", "unknown key"),
    ({"grid": {"kinematic.k_x": [1.0]}}, "grid.kinematic.k_x", "unknown key"),
    ({"grid": {"kinematic.k_a": [1.0, -2.0]}}, "grid.kinematic.k_a", "> 0"),
    ({"grid": {"kinematic.k_a": 2.0}}, "grid.kinematic.k_a", "expected a list"),
    ({"grid": {"kinematic.k_a": []}}, "grid.kinematic.k_a", "non-empty"),
    ({"grid": {"k_a": [1.0]}}, "grid.k_a", "under kinematic or dynamic"),
    ({"grid": {"dynamic.smc.k": [[1, 1]]}}, "grid.dynamic.smc.k", "3 numbers"),
    ({"grid": {"kinematic.shunting": [{"A": [1, 1, 1]}], "kinematic.shunting.B": [[1, 1, 1]]}},
     "grid.kinematic.shunting.B", "overlaps"),
    ({"seeds": [0, "one"]}, "seeds[1]", "integer"),
    ({"seeds": [1, 1]}, "seeds", "twice"),
    ({"noise_seeds": [-1]}, "noise_seeds[0]", "integer >= 0 or null"),
    ({"laws": ["BB+PID"]}, "laws", "unknown controller"),
    ({"laws": []}, "laws", "at least one"),
    ({"paths": ["square"]}, "paths", "unknown path 'square'"),
    ({"vehicles": 0}, "vehicles", "integer"),
    ({"batch": 0}, "batch", ">= 1"),
    ({"duration": "long"}, "duration", "number"),
    ({"dt": 1.0}, "dt", "longer than"),
])
def test_a_bad_sweep_file_is_a_config_error_naming_the_file_and_the_key(
        change: dict[str, object], key: str, problem: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_sweep({**GRID, **change}, "sweeps/bad.yaml")
    assert info.value.source == "sweeps/bad.yaml"
    assert info.value.key == key, str(info.value)
    assert problem in str(info.value)


def test_the_bundled_examples_load_by_name() -> None:
    for name in ("gains_example", "noise_example"):
        spec = load_sweep(name)
        assert spec.source.endswith(f"config/sweeps/{name}.yaml") and expand(spec)
    assert [p.gains for p in expand(load_sweep("gains_example"))] == [
        (("kinematic.k_a", v),) for v in (1.0, 2.0, 4.0)]
    with pytest.raises(ConfigError, match="cannot read"):
        load_sweep("no_such_sweep")


# --- the tables -----------------------------------------------------------------------------------------

def read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def test_montecarlo_csv_has_one_row_per_path_law_start_that_reads_back_exactly(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    montecarlo_cli.add_arguments(parser)
    out = tmp_path / "t" / "mc.csv"
    assert montecarlo_cli.run(parser.parse_args([
        "--vehicles", "3", "--duration", "0.5", "--settle", "0.25", "--paths", "straight,circle",
        "--laws", "CB+SMC,BB+BSMC", "--batch", "2", "--csv", str(out), "--no-progress"])) == 0
    capsys.readouterr()
    header, rows = read_csv(out)
    assert header == ["path", "law", "start", *START_COLUMNS, *metric_columns()]
    assert "vc_initial_u" in header and "tau_peak_N" in header and header[-1] == "converged"
    assert [(r["path"], r["law"], r["start"]) for r in rows[:4]] == [
        ("straight", "CB+SMC", "0"), ("straight", "CB+SMC", "1"), ("straight", "CB+SMC", "2"),
        ("straight", "BB+BSMC", "0")]
    assert len(rows) == 2 * 2 * 3
    result = run_montecarlo(MonteCarloConfig(vehicles=3, duration=0.5, settle=0.25,
                                             laws=("CB+SMC", "BB+BSMC")))
    m = result.metrics["circle/BB+BSMC"]
    row = next(r for r in rows if r["path"] == "circle" and r["law"] == "BB+BSMC" and r["start"] == "2")
    assert float(row["vc_initial_v"]) == m.vc_initial[2, 1]            # repr: the same float
    assert float(row["pos_err_final"]) == m.pos_err_final[2]
    assert float(row["x0"]) == result.initial_states["circle"][2, 0]


def test_sweep_writes_the_tables_and_the_plot_with_the_documented_columns(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    grid = tmp_path / "g.yaml"
    grid.write_text("laws: [BB+SMC, BB+BSMC]\npaths: [straight, circle]\nvehicles: 2\nduration: 0.4\n"
                    "settle: 0.2\ngrid:\n  kinematic.k_a: [1.0, 4.0]\n")
    parser = argparse.ArgumentParser()
    sweep_cli.add_arguments(parser)
    assert sweep_cli.run(parser.parse_args([str(grid), "--out", str(tmp_path / "o"), "--no-progress"])) == 0
    out = capsys.readouterr().out
    assert out.startswith("| point | kinematic.k_a | seed |") and "## Claims per point" in out
    assert "### point 1: k_a=4.0, seed=0" in out
    spec = load_sweep(grid)
    header, summary = read_csv(tmp_path / "o" / "sweep_summary.csv")
    assert header == summary_columns(spec)
    assert header[:9] == ["point", "kinematic.k_a", "seed", "noise_seed", "path", "law", "vehicles",
                          "converged", "vc_initial_u_median"]
    assert "pos_rmse_after_settle_p95" in header and header[-1] == "speed_jump_max"
    assert len(summary) == 2 * 2 * 2
    header, starts = read_csv(tmp_path / "o" / "sweep_starts.csv")
    assert header == start_columns(spec) and len(starts) == 2 * 2 * 2 * 2
    header, claims = read_csv(tmp_path / "o" / "sweep_claims.csv")
    assert header == claim_columns(spec) and {r["verdict"] for r in claims} <= {"yes", "partly", "NO",
                                                                                 "not measured"}
    assert (tmp_path / "o" / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the tables are the result's numbers, and k_a raises BB's bound (the speed jump claim evidence)
    result = run_sweep(spec)
    m = result.results[1].metrics["circle/BB+SMC"]
    row = next(r for r in summary if r["point"] == "1" and r["path"] == "circle" and r["law"] == "BB+SMC")
    assert float(row["pos_err_final_max"]) == float(np.max(m.pos_err_final))
    assert result.results[1].jump_bound["circle"][0] > result.results[0].jump_bound["circle"][0]  # type: ignore[index]


def test_sweep_bad_file_exits_2_naming_file_and_key(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    grid = tmp_path / "bad.yaml"
    grid.write_text("grid:\n  kinematic.k_a: [1.0]\nvehicels: 3\n")
    assert sweep_cli.main([str(grid), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"sweep: {grid}: vehicels: unknown key" in err


# --- --scheduler without a cluster ---------------------------------------------------------------------

def test_scheduler_without_dask_installed_says_what_to_install(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(DistributedError, match=r"pip install 'uuv-autopilot\[dask\]'"):
        connect("tcp://127.0.0.1:8786")
    parser = argparse.ArgumentParser()
    montecarlo_cli.add_arguments(parser)
    assert montecarlo_cli.run(parser.parse_args(["--vehicles", "1", "--duration", "0.1", "--no-progress",
                                                 "--scheduler", "tcp://127.0.0.1:8786"])) == 2
    captured = capsys.readouterr()
    assert "needs dask.distributed" in captured.err and captured.out == ""


@pytest.mark.parametrize("address", ["127.0.0.1:8786", "http://127.0.0.1:8786", "tcp://", "tcp://a b:1"])
def test_a_malformed_scheduler_address_is_refused(address: str) -> None:
    with pytest.raises(DistributedError, match="expects tcp://HOST:PORT"):
        check_address(address)


def test_scheduler_addresses_accepted() -> None:
    for address in ("tcp://127.0.0.1:8786", "tcp://scheduler.local:8786", "tls://[::1]:8786"):
        assert check_address(address) == address
