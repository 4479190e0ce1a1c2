"""Monte Carlo and sweep on a real dask.distributed cluster (sim/distributed.py): a LocalCluster
of 2 worker processes on loopback gives exactly the numbers of the in-process run (tables equal
byte for byte), noiseless and noisy; both workers take tasks; a dead address is a clear error.
Skipped when dask.distributed is not installed (``pip install 'uuv-autopilot[dask]'``)."""

from __future__ import annotations

import argparse
import json
import logging
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("distributed",
                    reason="dask.distributed is not installed: pip install 'uuv-autopilot[dask]'")

from distributed import LocalCluster

from sim import montecarlo_cli, sweep_cli
from sim.distributed import DistributedError, connect
from sim.metrics import METRIC_NAMES
from sim.montecarlo import MonteCarloConfig, run_montecarlo

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """A 2-worker cluster of processes, every socket on 127.0.0.1, no dashboard; closed after."""
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        cluster.wait_for_workers(2, timeout=60)
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        assert all(w.startswith("tcp://127.0.0.1:") for w in cluster.scheduler_info["workers"])
        yield address


def _mc_args(tmp: Path, *extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    montecarlo_cli.add_arguments(parser)
    return parser.parse_args(["--vehicles", "6", "--radius", "6", "--duration", "1.0", "--settle", "0.5",
                              "--seed", "4", "--paths", "straight,circle", "--laws", "CB+SMC,BB+BSMC",
                              "--batch", "2", "--no-progress", "--csv", str(tmp / "mc.csv"),
                              "--json", str(tmp / "mc.json"), *extra])


def _json_without_timing(path: Path) -> dict[str, Any]:
    data = json.loads(path.read_text())
    data["config"].pop("wall_time_s")
    data["config"].pop("scheduler", None)
    return data


@pytest.mark.parametrize("noise", [[], ["--noise-seed", "9"]], ids=["noiseless", "noisy"])
def test_montecarlo_on_two_workers_is_identical_to_the_local_run(
        scheduler: str, tmp_path: Path, noise: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    local, remote = tmp_path / "local", tmp_path / "remote"
    assert montecarlo_cli.run(_mc_args(local, *noise)) == 0
    local_out = capsys.readouterr().out
    assert montecarlo_cli.run(_mc_args(remote, *noise, "--scheduler", scheduler)) == 0
    remote_out = capsys.readouterr().out
    assert (local / "mc.csv").read_bytes() == (remote / "mc.csv").read_bytes()
    assert _json_without_timing(local / "mc.json") == _json_without_timing(remote / "mc.json")
    assert json.loads((remote / "mc.json").read_text())["config"]["scheduler"] == scheduler
    # the printed table and claims too (the last line names the wall time)
    assert local_out.split("s wall time")[-1] == remote_out.split("s wall time")[-1]
    assert local_out.splitlines()[:10] == remote_out.splitlines()[:10]
    assert len((local / "mc.csv").read_text().splitlines()) == 1 + 2 * 2 * 6


def test_the_runner_spreads_the_tasks_over_both_workers_and_keeps_their_order(scheduler: str) -> None:
    config = MonteCarloConfig(vehicles=8, duration=0.5, settle=0.25, paths=("circle",),
                              laws=("BB+SMC", "CB+SAT"), batch=1, seed=1)
    local = run_montecarlo(config)
    with connect(scheduler) as cluster:
        assert cluster.workers == 2
        remote = run_montecarlo(config, runner=cluster.runner)
        assert len(cluster.runner.workers_used) == 2, cluster.runner.workers_used
    for name, m in local.metrics.items():
        for key in METRIC_NAMES:
            assert np.array_equal(getattr(m, key), getattr(remote.metrics[name], key)), (name, key)


def test_sweep_on_two_workers_is_identical_to_the_local_run(
        scheduler: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    grid = tmp_path / "grid.yaml"
    grid.write_text("laws: [BB+SMC, BB+BSMC]\npaths: [circle]\nvehicles: 3\nduration: 0.6\nsettle: 0.3\n"
                    "batch: 2\nseeds: [0, 1]\nnoise_seeds: [null, 5]\ngrid:\n  kinematic.k_a: [1.0, 3.0]\n")

    def sweep(out: Path, *extra: str) -> None:
        parser = argparse.ArgumentParser()
        sweep_cli.add_arguments(parser)
        assert sweep_cli.run(parser.parse_args([str(grid), "--out", str(out), "--no-plot", "--no-progress",
                                                *extra])) == 0
    sweep(tmp_path / "local")
    sweep(tmp_path / "remote", "--scheduler", scheduler)
    capsys.readouterr()
    for name in ("sweep_summary.csv", "sweep_starts.csv", "sweep_claims.csv"):
        assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "remote" / name).read_bytes(), name
    assert len((tmp_path / "local" / "sweep_summary.csv").read_text().splitlines()) == 1 + 8 * 2


def test_no_scheduler_at_the_address_is_a_clear_error_and_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as s:  # a free loopback port with nothing listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DistributedError, match=f"no dask scheduler answers at tcp://127.0.0.1:{port}"):
        connect(f"tcp://127.0.0.1:{port}", timeout=1.0)
    parser = argparse.ArgumentParser()
    montecarlo_cli.add_arguments(parser)
    args = parser.parse_args(["--vehicles", "1", "--duration", "0.1", "--no-progress",
                              "--scheduler", "127.0.0.1:8786"])
    assert montecarlo_cli.run(args) == 2
    assert "expects tcp://HOST:PORT" in capsys.readouterr().err
