"""The bench command's framework (sim/bench/__init__.py) and the study's figures (sim/plots.py).

No timing is asserted: only that the figures are reported, compared and laid out as documented.
"""

from __future__ import annotations

import io
from pathlib import Path

from sim.bench import TARGETS, Case, Result, format_table, format_targets, measure_baseline, time_case

ROOT = Path(__file__).resolve().parents[1]


def test_a_case_is_timed_and_without_warmup_called_only_for_its_rounds() -> None:
    calls = []
    case = Case("count", lambda: lambda: calls.append(1), number=2, repeat=3, warmup=False)
    median, p90 = time_case(case)
    assert len(calls) == 6
    assert 0.0 <= median <= p90


def test_the_table_gives_the_figure_before_and_the_speed_up_when_a_baseline_was_measured() -> None:
    results = [Result("control", "a", 2e-6, 3e-6, 1, "call")]
    plain = format_table(results)
    assert "before" not in plain.splitlines()[0]
    table = format_table(results, {("control", "a"): 6e-6})
    assert "6.00 us" in table and "3.00x" in table


def test_every_target_is_listed_with_its_recorded_figure_and_measured_ones_get_a_verdict() -> None:
    batch = next(t for t in TARGETS if t.case == "hybrid BB+BSMC step, batch of 10000")
    results = [Result("control", batch.case or "", 1.5e-3, 2e-3, 10_000, "vehicle-step")]
    text = format_targets(results, {("control", batch.case or ""): 3.0e-3})
    lines = text.splitlines()
    assert len(lines) == 2 + len(TARGETS)
    row = next(line for line in lines if line.startswith(f"| {batch.what} |"))
    assert "3.8 ms (issue 12)" in row and "1.5 ms" in row and "2.00x" in row and "| yes |" in row
    assert any("not measured here" in line for line in lines)  # the process-level targets


def test_a_baseline_tree_runs_this_trees_cases_in_a_subprocess() -> None:
    # This very tree as its own baseline: the worker loads the case file and times it there.
    before = measure_baseline(ROOT, "allocation", only="pinv+scale (inside limits)")
    assert list(before) == [("allocation", "bluerov2 pinv+scale (inside limits)")]
    assert before[("allocation", "bluerov2 pinv+scale (inside limits)")] > 0.0


def test_figures_drawn_in_worker_processes_are_the_figures_drawn_in_one(tmp_path: Path) -> None:
    from sim.plots import write_figures
    from sim.study import StudyConfig, run_study, select_runs

    logs = run_study(select_runs(["BB+SMC", "BB+BSMC", "CB+SMC"]), StudyConfig(duration=0.5, dt=0.05),
                     io.StringIO()).logs
    serial = write_figures(logs, tmp_path / "one")
    forked = write_figures(logs, tmp_path / "two", jobs=2)
    assert [p.name for p in serial] == [p.name for p in forked]
    assert serial and all(p.stat().st_size > 0 for p in forked)
