"""The ``compare`` study (sim/study.py): run selection, the real CLI's outputs, the claims' verdicts
following the numbers, and the paper's claims measured on the full 60 s study (with one claim seed)."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.metrics import METRIC_NAMES, RunMetrics
from sim.study import (
    CLAIM_NOISY_LAWS,
    LAWS,
    NOISELESS_PATHS,
    NOISY_LAWS,
    SAT_LAWS,
    VC_DOT_SOURCES,
    Claim,
    ClaimRuns,
    RunSpec,
    StudyConfig,
    StudyError,
    StudyResult,
    all_runs,
    claim_runs,
    evaluate_claims,
    format_table,
    run_study,
    seed_claims,
    select_runs,
)

REPO = Path(__file__).resolve().parent.parent
ALL_NAMES = [s.name for s in all_runs()]
PER_AXIS = METRIC_NAMES[:5]


def compare(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "autopilot", "compare", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout, check=False)


# --- run selection --------------------------------------------------------------------------------

def test_default_study_is_the_papers_ten_runs_plus_the_four_noisy_ones() -> None:
    assert len(ALL_NAMES) == 14
    for path in ("straight", "circle"):
        assert all(f"{path}/{law}" in ALL_NAMES for law in LAWS)
    for scenario in ("circle-noisy", "circle-noisy-raw"):
        assert all(f"{scenario}/{law}" in ALL_NAMES for law in NOISY_LAWS)


def test_run_names_select_subsets_in_table_order() -> None:
    assert [s.name for s in select_runs(["circle/BB+BSMC"])] == ["circle/BB+BSMC"]
    assert [s.name for s in select_runs(["BB+BSMC"])] == ["straight/BB+BSMC", "circle/BB+BSMC"]
    assert [s.name for s in select_runs(["circle-noisy"])] == ["circle-noisy/CB+SAT",
                                                               "circle-noisy/BB+BSMC"]
    assert select_runs(["circle/CB+SAT", "straight/CB+SAT", "CB+SAT"]) == [
        RunSpec("straight", "CB+SAT"), RunSpec("circle", "CB+SAT")]
    assert len(select_runs([])) == 14


@pytest.mark.parametrize("bad", ["BB+PID", "square/BB+BSMC", "circle-noisy/BB+SMC", "circle/"])
def test_unknown_run_names_are_refused_with_the_valid_choices(bad: str) -> None:
    with pytest.raises(StudyError, match="unknown run") as err:
        select_runs([bad])
    assert "BB+BSMC" in str(err.value) and "circle-noisy" in str(err.value)


def test_cli_bad_run_name_exits_2_with_a_clear_message() -> None:
    proc = compare("circle/XX+YY", timeout=60)
    assert proc.returncode == 2
    assert "unknown run 'circle/XX+YY'" in proc.stderr
    assert proc.stdout == ""


def test_cli_bad_duration_exits_2() -> None:
    proc = compare("--duration", "-1", "BB+BSMC", timeout=60)
    assert proc.returncode == 2
    assert "--duration" in proc.stderr


def test_worker_processes_give_the_same_numbers_as_one_process() -> None:
    config = StudyConfig(duration=2.0, settle=1.0)
    specs = select_runs(["circle", "circle-noisy", "circle-noisy-raw"])
    one = run_study(specs, config, io.StringIO(), jobs=1)
    two = run_study(specs, config, io.StringIO(), jobs=2)
    assert list(one.logs) == list(two.logs)
    for name in one.logs:
        np.testing.assert_array_equal(one.logs[name].tau, two.logs[name].tau, err_msg=name)
        np.testing.assert_array_equal(one.logs[name].state, two.logs[name].state, err_msg=name)


def test_jobs_below_one_is_refused() -> None:
    with pytest.raises(StudyError, match="--jobs"):
        run_study(select_runs(["circle/BB+BSMC"]), StudyConfig(duration=1.0), io.StringIO(), jobs=0)


def test_negative_claim_seeds_are_refused() -> None:
    with pytest.raises(StudyError, match="--claim-seeds"):
        StudyConfig(claim_seeds=-1).validate()


def test_claim_runs_cover_both_vc_dot_sources_and_the_seeds_from_the_study_seed() -> None:
    assert claim_runs(StudyConfig()) == []          # claim_seeds 0: none
    names = [s.name for s in claim_runs(StudyConfig(seed=3, claim_seeds=2))]
    assert len(names) == len(set(names)) == 2 * 2 * 2 + 4 * 2 * 2
    assert "straight/BB+SAT/vc_dot=filtered" in names and "circle/CB+SAT/vc_dot=analytic" in names
    for law in CLAIM_NOISY_LAWS:
        for src in VC_DOT_SOURCES:
            assert [n for n in names if n.startswith(f"circle-noisy/{law}/vc_dot={src}/")] == [
                f"circle-noisy/{law}/vc_dot={src}/seed=3", f"circle-noisy/{law}/vc_dot={src}/seed=4"]
    assert not set(names) & set(ALL_NAMES)           # never a paper run's name


# --- the claims over seeds: verdicts follow the numbers (synthetic metrics, no simulation) ---------

def fake_metrics(tv: tuple[float, float, float] = (1.0, 1.0, 1.0),
                 reversals: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> RunMetrics:
    zero = np.zeros(3)
    return RunMetrics(zero, zero, np.asarray(tv, dtype=float), np.asarray(reversals, dtype=float), zero,
                      0.0, 0.0)


PAPER_LIKE_YAW_TV = {  # (law, source) -> yaw TV(tau)/s per seed, shaped like the measured study
    ("CB+SAT", "analytic"): [0.67, 0.41, 1.0], ("BB+BSMC", "analytic"): [3.0, 2.9, 2.9],
    ("BB+SAT", "analytic"): [3.4, 3.0, 3.1], ("CB+BSMC", "analytic"): [0.41, 0.38, 0.40],
    ("CB+SAT", "filtered"): [6.7, 6.0, 6.8], ("BB+BSMC", "filtered"): [3.0, 2.9, 2.9],
    ("BB+SAT", "filtered"): [3.3, 3.0, 3.1], ("CB+BSMC", "filtered"): [6.4, 6.0, 6.3],
}
CHATTER_EVERYWHERE, CHATTER_IN_YAW, CALM = (78.0, 77.0, 78.0), (0.05, 0.1, 79.0), (0.02, 0.07, 0.02)


def fake_claim_runs(yaw_tv: dict[tuple[str, str], list[float]],
                    reversals: dict[str, tuple[float, float, float]] | None = None) -> ClaimRuns:
    """Metrics for every claim run of 3 seeds (no logs): the noisy runs' yaw TV(tau)/s from
    ``yaw_tv``, the noiseless runs' reversals/s from ``reversals`` by name (default: SAT chatters on
    every axis with the analytic V_c_dot and in yaw only with the filtered one, straight CB+SAT calm)."""
    config = StudyConfig(claim_seeds=3)
    metrics: dict[str, RunMetrics] = {}
    for spec in claim_runs(config):
        if spec.noisy:
            metrics[spec.name] = fake_metrics(tv=(50.0, 50.0, yaw_tv[spec.law, spec.vc_dot][spec.seed]))
        else:
            default = (CALM if (spec.path, spec.law) == ("straight", "CB+SAT") else
                       CHATTER_EVERYWHERE if spec.vc_dot == "analytic" else CHATTER_IN_YAW)
            metrics[spec.name] = fake_metrics(reversals=(reversals or {}).get(spec.name, default))
    return ClaimRuns(tuple(config.claim_seed_list), metrics, {}, None)


def claims_of(runs: ClaimRuns | None) -> dict[str, Claim]:
    return {c.text: c for c in seed_claims(runs)}


def find(claims: dict[str, Claim], *words: str) -> Claim:
    found = [c for text, c in claims.items() if all(w in text for w in words)]
    assert len(found) == 1, (words, list(claims))
    return found[0]


def test_seed_claims_are_not_measured_without_claim_runs_and_in_the_report_after_the_paper_claims() -> None:
    claims = seed_claims(None)
    assert len(claims) == 10
    assert all(c.verdict == "not measured" and "--claim-seeds" in c.evidence for c in claims)
    paper = evaluate_claims({"circle/BB+BSMC": fake_metrics()})
    assert [c.text for c in paper[-10:]] == [c.text for c in claims]


def test_yaw_ratio_claim_counts_the_seeds_below_half() -> None:
    claims = claims_of(fake_claim_runs(PAPER_LIKE_YAW_TV))
    analytic = find(claims, "BB+BSMC's yaw moment varies less than half", "analytic")
    filtered = find(claims, "BB+BSMC's yaw moment varies less than half", "filtered")
    assert analytic.verdict == "NO" and "below 1/2 in 0 of 3 seeds" in analytic.evidence
    assert "per seed 0: 4.48, 1: 7.07, 2: 2.90" in analytic.evidence
    assert filtered.verdict == "yes" and "below 1/2 in 3 of 3 seeds" in filtered.evidence
    mixed = dict(PAPER_LIKE_YAW_TV)
    mixed["CB+SAT", "analytic"] = [0.67, 10.0, 1.0]          # one seed where CB+SAT is rough
    claim = find(claims_of(fake_claim_runs(mixed)), "less than half", "analytic")
    assert claim.verdict == "partly" and "below 1/2 in 1 of 3 seeds" in claim.evidence
    spread = find(claims, "yaw TV(tau)/s per law, median (range)", "analytic")
    assert spread.verdict == "info" and "CB+SAT 0.67 (0.41 to 1.00)" in spread.evidence
    assert "over 3 seeds 0-2" in spread.text


def test_kinematic_law_claim_compares_exchanging_either_law() -> None:
    claims = claims_of(fake_claim_runs(PAPER_LIKE_YAW_TV))
    for src in VC_DOT_SOURCES:        # BB rougher with analytic, CB rougher with filtered: both "the law"
        claim = find(claims, "the kinematic law, not the dynamic law", src)
        assert claim.verdict == "yes" and "in 3 of 3 seeds" in claim.evidence, claim.line()
    analytic = find(claims, "the kinematic law, not the dynamic law", "analytic")
    assert "BB+SAT 3.10 (3.00 to 3.40) vs CB+BSMC 0.4 (0.38 to 0.41)" in analytic.evidence
    dynamic_decides = dict(PAPER_LIKE_YAW_TV)    # SAT rough, BSMC smooth, whatever the kinematic law
    for law, tv in (("BB+SAT", 3.0), ("CB+SAT", 3.1), ("BB+BSMC", 0.5), ("CB+BSMC", 0.45)):
        dynamic_decides[law, "analytic"] = [tv] * 3
    claim = find(claims_of(fake_claim_runs(dynamic_decides)), "the kinematic law", "analytic")
    assert claim.verdict == "NO" and "in 0 of 3 seeds" in claim.evidence


def test_sat_chatter_claims_say_where_sat_chatters_per_vc_dot_source() -> None:
    claims = claims_of(fake_claim_runs(PAPER_LIKE_YAW_TV))
    filtered = find(claims, "filtered V_c_dot SAT chatters in yaw only")
    analytic = find(claims, "analytic V_c_dot SAT's yaw chatter leaks into X and Y")
    for claim in (filtered, analytic):
        assert claim.verdict == "yes" and "in 3 of 3 runs chattering in yaw" in claim.evidence, claim.line()
        assert "no axis chatters in straight/CB+SAT" in claim.evidence
    assert "straight/BB+SAT/vc_dot=filtered 0.05/0.1/79.00" in filtered.evidence
    leaky = fake_claim_runs(PAPER_LIKE_YAW_TV, {"circle/BB+SAT/vc_dot=filtered": (5.0, 0.1, 79.0),
                                                "circle/CB+SAT/vc_dot=analytic": (0.1, 0.1, 70.0)})
    claims = claims_of(leaky)
    assert find(claims, "filtered V_c_dot SAT chatters").verdict == "partly"
    assert "in 2 of 3 runs" in find(claims, "filtered V_c_dot SAT chatters").evidence
    assert find(claims, "analytic V_c_dot SAT's yaw chatter").verdict == "partly"
    calm = fake_claim_runs(PAPER_LIKE_YAW_TV, {RunSpec(p, law, "filtered").name: CALM
                                               for law in SAT_LAWS for p in NOISELESS_PATHS})
    assert find(claims_of(calm), "filtered V_c_dot SAT chatters").verdict == "NO"


def test_log_based_seed_claims_need_the_logs() -> None:
    claims = claims_of(fake_claim_runs(PAPER_LIKE_YAW_TV))
    assert find(claims, "V_c_dot term has under a quarter").verdict == "not measured"
    assert find(claims, "cancels most of the yaw torque's sensitivity").verdict == "not measured"


# --- a short study through the real command line ------------------------------------------------

@pytest.fixture(scope="module")
def short_cli(tmp_path_factory: pytest.TempPathFactory
              ) -> tuple[subprocess.CompletedProcess[str], Path, Path]:
    out = tmp_path_factory.mktemp("compare")
    json_path, plots = out / "study.json", out / "plots"
    proc = compare("--duration", "5", "--claim-seeds", "2", "--json", str(json_path), "--plots", str(plots))
    return proc, json_path, plots


def test_short_cli_run_writes_the_documented_json_layout(short_cli) -> None:
    proc, json_path, _ = short_cli
    assert proc.returncode == 0, proc.stderr
    data = json.loads(json_path.read_text())
    assert set(data) == {"runs", "config", "claim_runs", "actuated_runs"}
    assert list(data["runs"]) == ALL_NAMES
    assert len(data["actuated_runs"]) == 10  # every law on both paths, through the thrusters
    assert list(data["claim_runs"]) == [s.name for s in claim_runs(StudyConfig(claim_seeds=2))]
    # a claim run equal to a paper run is that run (default gains: vc_dot_source analytic, seed 0)
    twin = data["claim_runs"]["circle-noisy/BB+BSMC/vc_dot=analytic/seed=0"]
    assert twin == data["runs"]["circle-noisy/BB+BSMC"]
    assert data["claim_runs"]["straight/BB+SAT/vc_dot=analytic"] == data["runs"]["straight/BB+SAT"]
    assert data["claim_runs"]["circle/BB+SAT/vc_dot=filtered"] != data["runs"]["circle/BB+SAT"]
    for name, metrics in {**data["runs"], **data["claim_runs"]}.items():
        assert list(metrics) == list(METRIC_NAMES), name
        for key in PER_AXIS:
            assert isinstance(metrics[key], list) and len(metrics[key]) == 3, (name, key)
            assert all(isinstance(v, float) and np.isfinite(v) for v in metrics[key])
        for key in ("pos_rmse_after_settle", "pos_err_final"):
            assert isinstance(metrics[key], float) and np.isfinite(metrics[key]), (name, key)
    cfg = data["config"]
    assert cfg["duration_s"] == 5.0 and cfg["dt_s"] == 0.01 and cfg["vehicle"] == "paper_uuv"
    assert cfg["settle_s"] == 2.5   # the default 20 s is past the end: moved to half the duration
    assert cfg["noise"]["process_velocity_var"] == [1e-3, 1e-3, 1e-4]
    assert cfg["claim_seeds"] == [0, 1]


def test_short_cli_run_prints_the_table_and_the_claims(short_cli) -> None:
    proc, _, _ = short_cli
    lines = proc.stdout.splitlines()
    rows = [ln for ln in lines if ln.startswith("| ") and not ln.startswith("| run")]
    names = [r.split(" | ")[0][2:] for r in rows]
    assert names[:len(ALL_NAMES)] == ALL_NAMES
    assert all("-actuated/" in n for n in names[len(ALL_NAMES):])
    assert "## Claims of the paper, measured" in proc.stdout
    assert "BB removes CB's speed jump (straight): yes" in proc.stdout
    assert "100%" in proc.stderr   # the progress bar went to stderr, not into the table
    assert "14 runs, plus 24 claim runs (2 seeds 0-1, V_c_dot analytic and filtered)" in proc.stdout
    assert "plus 10 actuated runs" in proc.stdout and "## Through the thrusters" in proc.stdout
    claims = proc.stdout.split("## Claims of the paper, measured\n", 1)[1].splitlines()
    over_seeds = [ln for ln in claims if "2 seeds 0-1" in ln]
    assert len(over_seeds) == 8, over_seeds
    assert sum("below 1/2 in " in ln and " of 2 seeds" in ln for ln in over_seeds) == 2
    assert all("not measured" not in ln for ln in claims)


def test_short_cli_run_writes_the_papers_figures_as_png(short_cli) -> None:
    proc, _, plots = short_cli
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.name for p in plots.glob("*.png"))
    expected = {"fig04_straight_trajectories", "fig05_straight_velocity_CB_vs_BB",
                "fig06_straight_torque_SMC_vs_BSMC", "fig07_straight_torque_SAT_vs_BSMC",
                "fig08_circle_trajectories", "fig09_circle_velocity_CB_vs_BB",
                "fig10_circle_torque_SMC_vs_BSMC", "fig11_circle_torque_SAT_vs_BSMC",
                "fig12_circle-noisy_velocity", "fig12b_circle-noisy_torque"}
    assert expected <= {n[:-4] for n in names}
    for name in names:
        head = (plots / name).read_bytes()[:8]
        assert head == b"\x89PNG\r\n\x1a\n", name


def test_subset_writes_only_its_figures(tmp_path: Path) -> None:
    proc = compare("--duration", "1", "--settle", "0.5", "--plots", str(tmp_path), "--json",
                   str(tmp_path / "s.json"), "circle/BB+BSMC", "circle/BB+SAT", timeout=120)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "s.json").read_text())   # named runs: no claim runs by default
    assert data["claim_runs"] == {} and data["config"]["claim_seeds"] == []
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["fig08_circle_trajectories.png",
                                                              "fig11_circle_torque_SAT_vs_BSMC.png"]


# --- the full 60 s study: the paper's claims, measured -----------------------------------------------

@pytest.fixture(scope="module")
def study() -> StudyResult:
    return run_study(all_runs(), StudyConfig(), io.StringIO(), jobs=2)   # same numbers as jobs=1


@pytest.fixture(scope="module")
def claims_study() -> StudyResult:
    """The claim runs of seed 0 alone, 15 s (long enough for SAT's chattering to set in, about 12 s
    on BB+SAT), with the paper's noisy circle (whose twins among the claim runs are not flown)."""
    return run_study(select_runs(["circle-noisy"]), StudyConfig(duration=15.0, settle=7.5, claim_seeds=1),
                     io.StringIO(), jobs=2)


def axis_metric(study: StudyResult, name: str, key: str) -> np.ndarray:
    return np.asarray(getattr(study.metrics[name], key))


@pytest.mark.slow
@pytest.mark.parametrize("path", ["straight", "circle"])
def test_bsmc_reverses_its_torque_far_less_than_smc(study: StudyResult, path: str) -> None:
    bsmc = axis_metric(study, f"{path}/BB+BSMC", "tau_reversals_per_s")
    smc = axis_metric(study, f"{path}/BB+SMC", "tau_reversals_per_s")
    assert np.all(smc > 10.0)            # SMC chatters on every axis
    assert np.all(bsmc < 0.05 * smc)


@pytest.mark.slow
@pytest.mark.parametrize("path", ["straight", "circle"])
def test_bb_has_no_speed_jump_at_engage_where_cb_has(study: StudyResult, path: str) -> None:
    for dyn in ("SMC", "SAT"):
        bb = np.abs(axis_metric(study, f"{path}/BB+{dyn}", "vc_initial")).max()
        cb = np.abs(axis_metric(study, f"{path}/CB+{dyn}", "vc_initial")).max()
        assert cb > 5.0
        assert bb < 0.15 * cb
        assert bb < 0.65 + 2.0 * (1.0 + 1.0)   # |V_r| + k_a (B_1 + B_2)


@pytest.mark.slow
def test_every_noiseless_run_converges_to_the_path(study: StudyResult) -> None:
    for name in ALL_NAMES[:10]:
        m = study.metrics[name]
        assert m.pos_err_final < 0.25, name
        assert m.pos_rmse_after_settle < 0.25, name


@pytest.mark.slow
@pytest.mark.parametrize("path", ["straight", "circle"])
def test_sat_still_chatters_in_yaw(study: StudyResult, path: str) -> None:
    sat = axis_metric(study, f"{path}/BB+SAT", "tau_reversals_per_s")[2]
    bsmc = axis_metric(study, f"{path}/BB+BSMC", "tau_reversals_per_s")[2]
    assert sat > 10.0 and sat > 10.0 * bsmc


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["circle-noisy", "circle-noisy-raw"])
def test_under_noise_bb_bsmc_force_is_much_smoother_than_cb_sat(study: StudyResult, scenario: str) -> None:
    bb = axis_metric(study, f"{scenario}/BB+BSMC", "tau_tv_per_s")
    cb = axis_metric(study, f"{scenario}/CB+SAT", "tau_tv_per_s")
    assert np.all(bb[:2] < 0.3 * cb[:2])   # surge and sway force


def claim_yaw_tv(study: StudyResult, law: str, src: str, seed: int = 0) -> float:
    assert study.claim_runs is not None
    return float(study.claim_runs.metrics[f"circle-noisy/{law}/vc_dot={src}/seed={seed}"].tau_tv_per_s[2])


@pytest.mark.slow
def test_under_noise_the_kinematic_law_not_bsmc_sets_the_yaw_moment_variation(
        claims_study: StudyResult) -> None:
    study = claims_study
    # With the analytic V_c_dot, BB (either dynamic law) varies its yaw moment several times more than
    # CB (either): CB's analytic r_c_dot cancels the inner loop's feed-forward of the yaw-rate estimate.
    tv = {(law, src): claim_yaw_tv(study, law, src) for law in CLAIM_NOISY_LAWS for src in VC_DOT_SOURCES}
    assert min(tv["BB+SAT", "analytic"], tv["BB+BSMC", "analytic"]) > 3.0 * max(
        tv["CB+SAT", "analytic"], tv["CB+BSMC", "analytic"])
    # With the filtered one nothing cancels: BB+BSMC's yaw moment is below half of CB+SAT's.
    assert tv["BB+BSMC", "filtered"] < 0.5 * tv["CB+SAT", "filtered"]
    claims = {c.text: c for c in evaluate_claims(study.metrics, study.logs, study.config.settle,
                                                 study.claim_runs)}
    assert find(claims, "varies less than half", "analytic").verdict == "NO"
    assert find(claims, "varies less than half", "filtered").verdict == "yes"
    for src in VC_DOT_SOURCES:
        assert find(claims, "the kinematic law, not the dynamic law", src).verdict == "yes"
    assert find(claims, "V_c_dot term has under a quarter").verdict == "yes"
    assert find(claims, "cancels most of the yaw torque's sensitivity").verdict == "yes"


@pytest.mark.slow
@pytest.mark.parametrize("path", ["straight", "circle"])
def test_sat_chatters_in_yaw_only_with_a_filtered_vc_dot_and_on_every_axis_with_the_analytic(
        claims_study: StudyResult, path: str) -> None:
    runs = claims_study.claim_runs
    assert runs is not None
    filtered = np.asarray(runs.metrics[f"{path}/BB+SAT/vc_dot=filtered"].tau_reversals_per_s)
    analytic = np.asarray(runs.metrics[f"{path}/BB+SAT/vc_dot=analytic"].tau_reversals_per_s)
    assert filtered[2] > 10.0 and np.all(filtered[:2] < 1.0)
    assert np.all(analytic > 10.0)
    claims = {c.text: c for c in seed_claims(runs, claims_study.config.settle)}
    assert find(claims, "filtered V_c_dot SAT chatters in yaw only").verdict == "yes"
    assert find(claims, "analytic V_c_dot SAT's yaw chatter leaks into X and Y").verdict == "yes"


@pytest.mark.slow
def test_claim_runs_equal_to_paper_runs_are_those_runs(claims_study: StudyResult) -> None:
    runs = claims_study.claim_runs
    assert runs is not None and runs.seeds == (0,)
    for law in NOISY_LAWS:
        twin = runs.logs[f"circle-noisy/{law}/vc_dot=analytic/seed=0"]
        assert twin is claims_study.logs[f"circle-noisy/{law}"]
    assert len(runs.metrics) == len(runs.logs) == len(claim_runs(claims_study.config))
    claims = evaluate_claims(claims_study.metrics, claims_study.logs, claims_study.config.settle, runs)
    assert all(c.verdict != "not measured" for c in claims[-10:])


@pytest.mark.slow
@pytest.mark.parametrize("law", NOISY_LAWS)
def test_the_estimator_smooths_the_torque_of_both_laws(study: StudyResult, law: str) -> None:
    estimated = axis_metric(study, f"circle-noisy/{law}", "tau_tv_per_s")
    raw = axis_metric(study, f"circle-noisy-raw/{law}", "tau_tv_per_s")
    assert np.all(estimated < 0.5 * raw)


@pytest.mark.slow
def test_claims_section_reports_the_measured_verdicts(study: StudyResult) -> None:
    claims = {c.text: c for c in evaluate_claims(study.metrics, study.logs, study.config.settle)}
    for text in ("BB removes CB's speed jump (straight)", "BB removes CB's speed jump (circle)",
                 "BSMC removes SMC's chattering (straight)", "BSMC removes SMC's chattering (circle)",
                 "the estimator smooths BB+BSMC's torque", "the estimator smooths CB+SAT's torque"):
        assert claims[text].verdict == "yes", claims[text].line()
    over_seeds = {c.text for c in seed_claims(None)}      # without the claim runs: not measured
    assert all((c.verdict == "not measured") == (t in over_seeds) for t, c in claims.items())
    table = format_table(study.metrics)
    assert len(table.splitlines()) == 2 + 14


@pytest.mark.slow
def test_study_is_deterministic_for_the_noisy_runs(study: StudyResult) -> None:
    again = run_study(select_runs(["circle-noisy-raw/BB+BSMC"]), StudyConfig(duration=5.0, settle=1.0),
                      io.StringIO())
    first = study.logs["circle-noisy-raw/BB+BSMC"]
    np.testing.assert_array_equal(again.logs["circle-noisy-raw/BB+BSMC"].tau, first.tau[:501])


def test_actuated_runs_fly_the_allocation_and_saturate_with_cb() -> None:
    """The actuated runs fly each law through the paper UUV's thrusters: CB's speed jump on the
    circle asks for more than they give (the anti-windup's case), BB's start does not."""
    from sim.study import ACTUATED_PATHS, LAWS, StudyConfig, run_study, saturated_share

    result = run_study([], StudyConfig(duration=4.0, settle=2.0, actuated=True))
    assert set(result.actuated_logs) == {f"{p}/{law}" for p in ACTUATED_PATHS for law in LAWS}
    cb = result.actuated_logs["circle-actuated/CB+SMC"]
    bb = result.actuated_logs["circle-actuated/BB+BSMC"]
    assert saturated_share(cb) > 0.0
    assert saturated_share(bb) == 0.0
    # what the plant got is what the thrusters give: within their limits, finite
    assert np.all(np.isfinite(cb.tau)) and np.max(np.abs(cb.tau[:, 1])) <= 120.0 + 1e-9
    doc = result.as_json()
    assert doc["runs"] == {}
    assert doc["actuated_runs"]["circle-actuated/CB+SMC"]["saturated_share"] > 0.0
