"""The README's two set-up commands exist as written, and the demo works on a fresh clone; the
demo's orchestration (flights at once, a failure reported and the others stopped) keeps its
tables."""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_readme_shows_exactly_the_two_setup_commands_and_make_has_them() -> None:
    readme = (ROOT / "README.md").read_text()
    setup = readme.split("## Set-up: two commands", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"^    (make \w+)", setup, flags=re.M)
    assert commands == ["make demo", "make test"]
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^demo: .*\n\t\$\(BIN\)/uuv-autopilot demo$", makefile, flags=re.M)
    assert re.search(r"^test: .*\n(\t.*\n)*\t\$\(BIN\)/python -m pytest", makefile, flags=re.M)
    ci = (ROOT / ".ci" / "run").read_text()
    assert "make test" in ci


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_demo_runs_and_passes_on_a_fresh_clone(tmp_path: Path) -> None:
    """Clone the committed tree and run the demo from the clone's own code and config."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs the project's git repository")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "--quiet", "--no-hardlinks", str(ROOT), str(clone)], check=True,
                   timeout=60)
    env = {k: v for k, v in os.environ.items() if k != "UUV_AUTOPILOT_CONFIG"}
    env["PYTHONPATH"] = str(clone)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "autopilot", "demo", "--duration", "30", "--out", str(out)],
        cwd=clone, env=env, capture_output=True, text=True, timeout=220)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    assert "tracking holds" in proc.stdout
    assert re.search(r"^\| circle \| \d", proc.stdout, flags=re.M)
    assert re.search(r"^\| straight \| \d", proc.stdout, flags=re.M)
    assert (out / "demo_circle.png").stat().st_size > 10_000
    assert (out / "demo.json").exists()
    # The clone's code was the code that ran (not the working tree's).
    assert str(clone) in subprocess.run(
        [sys.executable, "-c", "import autopilot; print(autopilot.__file__)"], env=env, cwd=tmp_path,
        capture_output=True, text=True, check=True).stdout


# --- the demo's orchestration (issue 12): flights at once, offline references in a worker ---

def _plan(tmp_path: Path, *paths: str) -> list[tuple[str, str, Path]]:
    return [("BB+BSMC", p, tmp_path) for p in paths]


def _demo_args(**kw: object) -> argparse.Namespace:
    from sim import demo

    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    args = parser.parse_args([])
    args.duration = 1.0
    for k, v in kw.items():
        setattr(args, k, v)
    return args


def test_flights_at_once_keep_the_plans_order_and_each_its_own_law(tmp_path: Path, monkeypatch) -> None:
    """Flights finish in any order; the results come in the plan's, each with its own law."""
    from sim import demo

    delay = {"circle": 0.3, "straight": 0.0, "helix": 0.1}
    seen: list[tuple[str, str]] = []

    def fake_fly(path: str, args: argparse.Namespace, out: Path, *, offline=None, abort=None):
        time.sleep(delay[path])
        seen.append((path, args.controller))
        return demo.PathResult(path, {}, 0.0, 0, 0.0, True, {}, {}, {}, args.controller)

    monkeypatch.setattr(demo, "fly", fake_fly)
    plan = [("BB+BSMC", "circle", tmp_path), ("BB+BSMC", "straight", tmp_path),
            ("CB+SAT", "helix", tmp_path)]
    got: list[str] = []
    results = demo.fly_all(plan, _demo_args(jobs=3), None, lambda r: got.append(r.path))
    assert results is not None
    assert [(r.path, r.law) for r in results] == [("circle", "BB+BSMC"), ("straight", "BB+BSMC"),
                                                  ("helix", "CB+SAT")]
    assert sorted(seen) == sorted((p, law) for law, p, _ in plan)
    assert got == ["straight", "helix", "circle"]      # as they came


def test_a_failed_flight_is_reported_and_stops_the_others(tmp_path: Path, monkeypatch, capsys) -> None:
    from sim import demo

    def fake_fly(path: str, args: argparse.Namespace, out: Path, *, offline=None, abort=None):
        if path == "straight":
            time.sleep(0.1)
            raise RuntimeError("the service never engaged (see service.log)")
        assert abort is not None
        if not abort.wait(30.0):        # a long flight: ends only because the other failed
            raise AssertionError("not aborted")
        raise demo.FlightAbortedError(f"{path}: stopped during its flight")

    monkeypatch.setattr(demo, "fly", fake_fly)
    t0 = time.monotonic()
    assert demo.fly_all(_plan(tmp_path, "circle", "straight"), _demo_args(jobs=2)) is None
    assert time.monotonic() - t0 < 20.0
    err = capsys.readouterr().err
    assert "demo: straight with BB+BSMC failed: the service never engaged (see service.log)" in err
    assert "demo: circle with BB+BSMC stopped: another flight failed" in err


def test_a_failed_flight_fails_the_demo_with_exit_1(tmp_path: Path, monkeypatch, capsys) -> None:
    from sim import demo

    def fake_fly(path: str, args: argparse.Namespace, out: Path, *, offline=None, abort=None):
        raise RuntimeError("the SITL vehicle did not report its port (exit 1)")

    monkeypatch.setattr(demo, "fly", fake_fly)
    args = _demo_args(paths="circle", out=str(tmp_path / "out"), duration=None)
    assert demo.run(args) == 1
    assert "demo: circle with BB+BSMC failed: the SITL vehicle did not report its port" in \
        capsys.readouterr().err


def test_jobs_default_to_one_per_core_in_lockstep_and_one_in_real_time() -> None:
    from sim import demo

    cores = demo._cores()
    assert demo._jobs(_demo_args(), 8) == min(8, cores)
    assert demo._jobs(_demo_args(), 1) == 1
    assert demo._jobs(_demo_args(lockstep=False), 8) == 1
    assert demo._jobs(_demo_args(jobs=3), 8) == 3
    assert demo._jobs(_demo_args(jobs=3), 2) == 2
    with demo._offline_worker(_demo_args(lockstep=False)) as worker:
        assert worker is None       # real time: offline after each flight, in this process


@pytest.mark.parametrize("value", ["0", "-1"])
def test_jobs_below_one_are_refused_before_anything_runs(value: str) -> None:
    from autopilot.cli import main

    assert main(["demo", "--jobs", value]) == 2


def test_demo_parser_lists_the_sensor_models_without_importing_the_estimator() -> None:
    code = ("import sys, argparse; from sim import demo; p = argparse.ArgumentParser(); "
            "demo.add_arguments(p); print('filterpy' in sys.modules, 'scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout
    assert out.split() == ["False", "False"]
    from sim import demo
    from sim.noise import sensor_model_names

    assert demo._sensor_model_names() == sensor_model_names()


def test_stop_all_signals_every_process_at_once_and_kills_the_stubborn(tmp_path: Path) -> None:
    from sim.processes import stop_all_popen

    sleeper = "import time; print('ready', flush=True); time.sleep(60)"
    polite = [subprocess.Popen([sys.executable, "-c", sleeper], stdout=subprocess.PIPE, text=True)
              for _ in range(2)]
    stubborn = subprocess.Popen([sys.executable, "-c",
                                 "import signal, sys, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                                 "print('ready', flush=True); time.sleep(60)"], stdout=subprocess.PIPE,
                                text=True)
    # every one past start-up (a fixed sleep was not, on a loaded machine): SIGINT then raises
    # KeyboardInterrupt in the polite ones
    for proc in (*polite, stubborn):
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    codes = stop_all_popen([*polite, stubborn], timeout=2.0)
    assert all(c in (1, -2) for c in codes[:2])  # KeyboardInterrupt (-2: re-raised as SIGINT)
    assert codes[2] == -9                        # SIGKILL after the time-out
    assert all(p.poll() is not None for p in polite) and stubborn.poll() is not None
    for proc in (*polite, stubborn):
        assert proc.stdout is not None
        proc.stdout.close()


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_flights_at_once_print_the_tables_of_flights_one_at_a_time(tmp_path: Path) -> None:
    """Lock-stepped flights are deterministic: two at once (each its own SITL + service pair,
    the offline references in a worker) print the same tables as one after the other."""
    tables = []
    for jobs in ("1", "2"):
        out = tmp_path / f"jobs{jobs}"
        proc = subprocess.run(
            [sys.executable, "-m", "autopilot", "demo", "--duration", "10", "--settle", "5", "--bound", "1e9",
             "--jobs", jobs, "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=280)
        assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
        assert f"{jobs} at once" in proc.stdout
        assert (out / "demo_circle.png").stat().st_size > 10_000
        assert (out / "demo_straight.png").stat().st_size > 10_000
        phases = json.loads((out / "demo.json").read_text())["circle"]["wall_phases"]
        assert set(phases) == {"start_s", "fly_s", "stop_s", "analyse_s"}
        tables.append([line.replace(str(out), "OUT") for line in proc.stdout.splitlines()
                       if not line.startswith("Timing")])
    assert tables[0] == tables[1]
    assert any(line.startswith("| circle | ") for line in tables[0])
