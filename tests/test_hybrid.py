"""The hybrid controller in closed loop with the vehicle model (its own small loop, dt 0.01 s),
the registry that builds it by name, and the gains file."""

from __future__ import annotations

import copy
import inspect
import math

import numpy as np
import pytest

from autopilot.config import ConfigError
from autopilot.control import (
    PAPER_COMBINATIONS,
    BioinspiredBackstepping,
    BioinspiredSlidingMode,
    ConventionalBackstepping,
    SlidingModeBase,
    SlidingModeSat,
    SlidingModeSgn,
    build_controller,
    controller_names,
    controller_settings,
    load_gains,
)
from autopilot.guidance import paper_circle, paper_straight
from autopilot.state import Estimate, NonFiniteInputError, Reference
from autopilot.vehicle.model import load_vehicle

DT = 0.01
MODEL = load_vehicle("paper_uuv")
PATHS = (paper_straight(), paper_circle())


def stacked_reference(paths, t):
    refs = [p.sample(t) for p in paths]
    return Reference(*(np.stack([getattr(r, f) for r in refs]) for f in ("eta", "eta_dot", "eta_ddot")), t)


def closed_loop(controller, steps, paths=PATHS, eta0=(0.0, 0.0, 0.0), limit=None):
    """Fly len(paths) vehicles (one per path, a batch) from rest at eta0; the allocator, when
    ``limit`` is given, achieves clip(tau, -limit, limit). Returns logged arrays (time first)."""
    n = len(paths)
    state = np.tile(np.concatenate([eta0, np.zeros(3)]), (n, 1))
    log = {"eta": [], "vc": [], "tau": [], "S": [], "L_dyn": [], "L_kin": [], "e_ned": [], "integral": []}
    achieved = None
    for k in range(steps):
        t = k * DT
        cmd = controller.step(Estimate(state[:, :3], state[:, 3:], None, t), stacked_reference(paths, t), DT,
                              achieved_tau=achieved)
        applied = cmd.tau if limit is None else np.clip(cmd.tau, -limit, limit)
        achieved = None if limit is None else applied
        log["eta"].append(state[:, :3])
        log["vc"].append(cmd.velocity)
        log["tau"].append(cmd.tau)
        for key in ("S", "L_dyn", "L_kin", "e_ned", "integral"):
            log[key].append(cmd.internals.get(key, np.zeros((n, 3))))
        state = MODEL.rk4_step(state, applied, DT)
    out = {key: np.array(v) for key, v in log.items()}
    out["final_eta"] = state[:, :3]
    return out


@pytest.fixture(scope="module")
def paper_runs():
    """The paper's five runs, 60 s, both paths at once (a batch of two vehicles); the tests that
    use it are marked slow (``make check`` leaves them to ``make test``)."""
    return {name: closed_loop(build_controller(name, MODEL), 6000) for name in PAPER_COMBINATIONS}


def reversals(tau, rtol=1e-6):
    """Sign changes of the step-to-step increment of tau, per axis; increments below rtol of the
    axis's peak are rounding, not reversals (as sim/metrics.py counts them)."""
    inc = np.diff(tau, axis=0)
    inc = np.where(np.abs(inc) > rtol * np.abs(tau).max(axis=0), inc, 0.0)
    nz = [row[row != 0] for row in inc.T]
    return np.array([np.count_nonzero(np.diff(np.sign(r))) for r in nz])


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_COMBINATIONS)
def test_every_paper_combination_converges_to_both_paths(paper_runs, name):
    run = paper_runs[name]
    final_ref = stacked_reference(PATHS, 6000 * DT).eta
    pos_err = np.hypot(*(final_ref - run["final_eta"])[:, :2].T)
    assert np.all(pos_err < 0.25), pos_err
    heading_err = np.abs((final_ref[:, 2] - run["final_eta"][:, 2] + math.pi) % (2 * math.pi) - math.pi)
    assert np.all(heading_err < 0.05), heading_err
    late = np.hypot(run["e_ned"][-1000:, :, 0], run["e_ned"][-1000:, :, 1])
    assert np.all(np.sqrt((late**2).mean(axis=0)) < 0.25)
    assert np.all(np.isfinite(run["tau"]))


@pytest.mark.slow
def test_bsmc_has_far_fewer_torque_reversals_than_smc(paper_runs):
    for vehicle, path in enumerate(("straight", "circle")):
        smc = reversals(paper_runs["BB+SMC"]["tau"][:, vehicle])
        bsmc = reversals(paper_runs["BB+BSMC"]["tau"][:, vehicle])
        assert np.all(smc > 1000), (path, smc)          # sgn(S) chatters at the sample rate
        assert np.all(bsmc * 50 < smc), (path, bsmc, smc)


@pytest.mark.slow
def test_bb_removes_the_speed_jump_of_cb_at_engage(paper_runs):
    for vehicle in range(2):
        V_r = stacked_reference(PATHS, 0.0).body_velocity[vehicle]
        bound = math.hypot(V_r[0], V_r[1]) + 2.0 * (1.0 + 1.0)
        bb = paper_runs["BB+BSMC"]["vc"][0, vehicle]
        cb = paper_runs["CB+SMC"]["vc"][0, vehicle]
        assert np.all(np.abs(bb[:2]) <= bound)
        assert np.hypot(*cb[:2]) > 2.0 * np.hypot(*bb[:2])
        # and BB's command moves smoothly: its largest one-step change is far below CB's jump
        bb_step = np.abs(np.diff(paper_runs["BB+BSMC"]["vc"][:, vehicle], axis=0)).max()
        assert bb_step < 0.2 and bb_step < 0.05 * np.hypot(*cb[:2])


@pytest.mark.slow
def test_lyapunov_function_decreases_along_the_nominal_bb_bsmc_run(paper_runs):
    """V_o = V_p + V_z (paper §3.4; V_z is eq. 21): V_p = 1/2 |e|^2 + sum k_i / (2 B_i) L_i^2,
    V_z = 1/2 S^T S + 1/(2 B_4) L_4^T L_4. During the soft start (the first ~2 s) the applied
    wrench is a fraction of the law's, so V_o may rise; afterwards it never increases, and the
    kinematic part falls by three orders of magnitude."""
    run = paper_runs["BB+BSMC"]
    gains = np.array([2.0, 2.0, 1.0])
    e, L, S, L4 = run["e_ned"], run["L_kin"], run["S"], run["L_dyn"]
    V_p = 0.5 * (e**2).sum(-1) + 0.5 * (gains * L**2).sum(-1)
    V_z = 0.5 * (S**2).sum(-1) + 0.5 * (L4**2).sum(-1)
    V_o = V_p + V_z
    after_soft_start = V_o[round(2.5 / DT):]
    assert np.all(np.diff(after_soft_start, axis=0) <= 1e-9 * V_o[0])
    assert np.all(V_o[-1] < 0.2 * V_o[0])
    assert np.all(V_p[-1] < 1e-3 * V_p[0])


def test_conditional_integration_limits_windup_when_the_thrusters_saturate():
    """Thrusters limited to 15 N: the circle's engage saturates surge and sway for seconds. With
    the integral frozen on saturated axes it stays small, and the vehicle settles closer."""
    runs = {}
    circle = (paper_circle(),)
    for mode in ("conditional", "off"):
        gains = {"dynamic": {"anti_windup": {"mode": mode}}}
        runs[mode] = closed_loop(build_controller("BB+BSMC", MODEL, gains), 3500, circle, limit=15.0)
    assert np.mean(np.abs(runs["conditional"]["tau"][:1000, 0, :2]) > 15.0) > 0.1  # it did saturate
    wound = np.abs(runs["off"]["integral"]).max(axis=0)
    clamped = np.abs(runs["conditional"]["integral"]).max(axis=0)
    assert np.all(clamped <= wound + 1e-12)
    assert clamped[0, :2].sum() < 0.5 * wound[0, :2].sum()
    settled = {mode: np.hypot(*run["e_ned"][-1, 0, :2]) for mode, run in runs.items()}
    assert settled["conditional"] < 0.05 and settled["conditional"] < 0.5 * settled["off"]


# -- the contract ---------------------------------------------------------------------------------

def recorded_inputs(steps=60):
    """Estimates and references of a short single-vehicle closed loop (BB+SMC drives it), from a
    start that makes the errors of mixed signs (so that both bounds B and D of a shunting matter)."""
    controller, out = build_controller("BB+SMC", MODEL), []
    state = np.array([8.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    path = paper_circle()
    for k in range(steps):
        est, ref = Estimate(state[:3], state[3:], None, k * DT), path.sample(k * DT)
        tau = controller.step(est, ref, DT).tau
        out.append((est, ref, np.clip(tau, -20.0, 20.0)))
        state = MODEL.rk4_step(state, tau, DT)
    return out


INPUTS = recorded_inputs()


def replay(controller, inputs=INPUTS, n=None):
    outs = []
    for i, (est, ref, _) in enumerate(inputs):
        achieved = None if i == 0 else inputs[i - 1][2]
        if n is not None:
            est = Estimate(np.tile(est.eta, (n, 1)), np.tile(est.nu, (n, 1)), None, est.t)
            ref = Reference(*(np.tile(a, (n, 1)) for a in (ref.eta, ref.eta_dot, ref.eta_ddot)), ref.t)
            achieved = None if achieved is None else np.tile(achieved, (n, 1))
        outs.append(controller.step(est, ref, DT, achieved_tau=achieved))
    return outs


@pytest.mark.parametrize("name", controller_names())
def test_deterministic_resettable_and_a_batch_is_n_singles(name):
    a, b = build_controller(name, MODEL), build_controller(name, MODEL)
    run_a, run_b = replay(a), replay(b)
    a.reset()
    run_c = replay(a)
    run_n = replay(build_controller(name, MODEL), n=5)
    assert a.name == name
    for x, y, z, n in zip(run_a, run_b, run_c, run_n, strict=True):
        np.testing.assert_array_equal(x.tau, y.tau)
        np.testing.assert_array_equal(x.tau, z.tau)
        np.testing.assert_array_equal(x.velocity, z.velocity)
        assert n.tau.shape == (5, 3)
        np.testing.assert_allclose(n.tau, np.tile(x.tau, (5, 1)), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(n.velocity, np.tile(x.velocity, (5, 1)), rtol=1e-12, atol=1e-12)
        for key, value in x.internals.items():
            np.testing.assert_allclose(n.internals[key], np.tile(value, (5, 1)), rtol=1e-12, atol=1e-12)
    required = {"e_ned", "e_vel", "S"} | ({"L_kin"} if name.startswith("BB") else set()) \
        | ({"L_dyn"} if name.endswith("BSMC") else set())
    assert required <= set(run_a[0].internals)
    assert np.abs(run_a[1].tau).max() > 0.0  # no zero-output trap after engage or reset


@pytest.mark.parametrize("where", ["eta", "nu", "nu_dot", "ref.eta", "ref.eta_dot", "ref.eta_ddot",
                                   "achieved"])
def test_non_finite_input_raises_before_either_loop_changes(where):
    law, twin = build_controller("BB+BSMC", MODEL), build_controller("BB+BSMC", MODEL)
    est, ref, tau = INPUTS[0]
    law.step(est, ref, DT)
    twin.step(est, ref, DT)
    est, ref, _ = INPUTS[1]
    bad, achieved = np.array([math.nan, 0.0, 0.0]), None
    if where == "achieved":
        achieved = bad
    elif where.startswith("ref."):
        field = where[4:]
        ref = Reference(**{**ref.__dict__, field: getattr(ref, field) + bad})
    elif where == "nu_dot":
        est = Estimate(est.eta, est.nu, bad)
    else:
        est = Estimate(**{**est.__dict__, where: getattr(est, where) + bad})
    with pytest.raises(NonFiniteInputError, match=where.replace("achieved", "achieved_tau").split(".")[-1]):
        law.step(est, ref, DT, achieved_tau=achieved)
    est, ref, _ = INPUTS[1]
    a, b = law.step(est, ref, DT, achieved_tau=tau), twin.step(est, ref, DT, achieved_tau=tau)
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(a.velocity, b.velocity)
    assert law.elapsed == twin.elapsed == pytest.approx(2 * DT)


def test_inputs_are_not_mutated():
    est, ref, tau = INPUTS[5]
    arrays = (est.eta, est.nu, ref.eta, ref.eta_dot, ref.eta_ddot, tau)
    kept = [a.copy() for a in arrays]
    controller = build_controller("CB+SAT", MODEL)
    for _ in range(3):
        cmd = controller.step(est, ref, DT, achieved_tau=tau)
    for a, b in zip(arrays, kept, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not any(np.shares_memory(cmd.tau, a) for a in arrays)


# -- the registry and the gains file --------------------------------------------------------------

def test_every_combination_is_buildable_by_name():
    assert set(PAPER_COMBINATIONS) <= set(controller_names())
    assert set(controller_names()) == {f"{k}+{d}" for k in ("CB", "BB") for d in ("SMC", "SAT", "BSMC")}
    for name in controller_names():
        assert build_controller(name, MODEL).name == name
    with pytest.raises(ConfigError, match=r"unknown controller 'BB\+PID'.*BB\+BSMC"):
        build_controller("BB+PID", MODEL)


@pytest.mark.parametrize("gains, key", [
    ({"kinematic": {"k_c": 1.0}}, "kinematic.k_c: unknown key"),
    ({"dynamic": {"bsmc": {"E": [1, 1, 1]}}}, "dynamic.bsmc.E: unknown key"),
    ({"dynamic": {"anti_windup": {"modes": "off"}}}, "dynamic.anti_windup.modes: unknown key"),
    ({"controller": "BB+BSMC"}, "controller: unknown key"),
    ({"kinematic": {"k_a": "two"}}, "kinematic.k_a: expected a number"),
    ({"dynamic": {"smc": {"k": [1, 2]}}}, "dynamic.smc.k: expected 3 numbers"),
    ({"dynamic": {"accel_source": "raw"}}, "dynamic.accel_source: expected one of"),
    ({"dynamic": {"anti_windup": "sometimes"}}, "dynamic.anti_windup: expected one of"),
    ({"dynamic": {"anti_windup": 3}}, "dynamic.anti_windup: expected a mapping"),
])
def test_bad_gains_name_the_file_and_the_key(gains, key):
    with pytest.raises(ConfigError, match=f"^gains.yaml: {key}"):
        build_controller("CB+SMC", MODEL, gains, source="gains.yaml")


def test_anti_windup_may_be_given_as_a_mode_or_a_bool():
    outs = {}
    for key, value in (("section", {"mode": "off"}), ("mode", "off"), ("bool", False), ("on", True)):
        outs[key] = history(build_controller("BB+BSMC", MODEL, {"dynamic": {"anti_windup": value}}))
    np.testing.assert_array_equal(outs["section"], outs["mode"])
    np.testing.assert_array_equal(outs["section"], outs["bool"])
    np.testing.assert_array_equal(outs["on"], history(build_controller("BB+BSMC", MODEL, {})))
    assert not np.array_equal(outs["on"], outs["bool"])


def leaf_keys(mapping, prefix=""):
    for key, value in mapping.items():
        if isinstance(value, dict):
            yield from leaf_keys(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}"


def with_value(gains, dotted, value):
    out = copy.deepcopy(gains)
    node = out
    *parents, last = dotted.split(".")
    for p in parents:
        node = node.setdefault(p, {})
    node[last] = value
    return out


# key -> (changed value, combination that uses it, other settings that make it matter)
KEY_CHANGES = {
    "kinematic.k_a": (3.0, "BB+BSMC", {}),
    "kinematic.k_b": (2.0, "BB+BSMC", {}),
    "kinematic.vc_dot_source": ("filtered", "BB+BSMC", {}),
    "kinematic.vc_dot_time_constant": (0.5, "BB+BSMC", {"kinematic.vc_dot_source": "filtered"}),
    "kinematic.shunting.A": ([2.0, 2.0, 2.0], "BB+BSMC", {}),
    "kinematic.shunting.B": ([2.0, 2.0, 2.0], "BB+BSMC", {}),
    "kinematic.shunting.D": ([2.0, 2.0, 2.0], "BB+BSMC", {}),
    "dynamic.Gamma": ([2.0, 2.0, 2.0], "BB+BSMC", {}),
    "dynamic.k_s": ([2.0, 2.0, 2.0], "BB+BSMC", {}),
    "dynamic.soft_start_sigma": (0.1, "BB+BSMC", {}),
    "dynamic.accel_source": ("filtered", "BB+BSMC", {}),
    "dynamic.accel_time_constant": (0.5, "BB+BSMC", {"dynamic.accel_source": "filtered"}),
    "dynamic.anti_windup.mode": ("off", "BB+BSMC", {}),
    "dynamic.anti_windup.tolerance": (1e6, "BB+BSMC", {}),
    "dynamic.smc.k": ([3.0, 3.0, 0.3], "BB+SMC", {}),
    "dynamic.sat.k_sat": ([0.05, 0.05, 0.05], "BB+SAT", {}),  # 3 S saturates throughout
    "dynamic.sat.limit": ([2.0, 2.0, 0.05], "BB+SAT", {}),
    "dynamic.bsmc.A": ([1.0, 1.0, 1.0], "BB+BSMC", {}),
    "dynamic.bsmc.B": ([2.0, 2.0, 2.0], "BB+BSMC", {}),
    "dynamic.bsmc.D": ([2.0, 2.0, 2.0], "BB+BSMC", {}),
}


def test_the_gains_file_holds_the_papers_values_and_every_key_is_tested():
    gains = load_gains()
    # the heave channel's keys are tested by tests/test_depth_channel.py (HEAVE_KEY_CHANGES)
    assert {k for k in leaf_keys(gains) if not k.startswith("heave.")} == set(KEY_CHANGES)
    assert gains["kinematic"]["k_a"] == 2.0 and gains["kinematic"]["k_b"] == 1.0
    assert gains["dynamic"]["smc"]["k"] == [2.0, 2.0, 0.2]
    assert gains["dynamic"]["sat"]["limit"] == [1.0, 1.0, 0.03]
    assert gains["dynamic"]["bsmc"]["A"] == [3.0, 3.0, 3.0]
    # The code's defaults are the file's values: an empty mapping builds the same controller.
    for name in PAPER_COMBINATIONS:
        a, b = replay(build_controller(name, MODEL, {})), replay(build_controller(name, MODEL))
        np.testing.assert_array_equal(a[-1].tau, b[-1].tau)


def test_the_gains_file_is_the_only_place_a_gain_is_defaulted():
    """The law classes have no defaults: every gain and option comes from config/controller.yaml."""
    for cls in (ConventionalBackstepping, BioinspiredBackstepping, SlidingModeBase, SlidingModeSgn,
                SlidingModeSat, BioinspiredSlidingMode):
        defaulted = [p.name for p in inspect.signature(cls).parameters.values()
                     if p.default is not inspect.Parameter.empty]
        assert defaulted == [], (cls.__name__, defaulted)
    # A gains file that leaves keys out takes the bundled file's values for them.
    settings = controller_settings({"dynamic": {"anti_windup": "off", "smc": {"k": 3.0}}})
    paper = controller_settings()
    assert settings.dynamic["anti_windup"] == "off"
    assert settings.dynamic["anti_windup_tolerance"] == paper.dynamic["anti_windup_tolerance"]
    assert settings.switching["SMC"]["k"] == (3.0, 3.0, 3.0)
    assert settings.kinematic == paper.kinematic and settings.switching["BSMC"] == paper.switching["BSMC"]


def history(controller):
    outs = replay(controller)
    return np.concatenate([np.array([o.tau for o in outs]), np.array([o.velocity for o in outs])])


@pytest.mark.parametrize("key", sorted(KEY_CHANGES))
def test_every_configured_gain_is_applied(key):
    value, name, context = KEY_CHANGES[key]
    base = load_gains()
    for k, v in context.items():
        base = with_value(base, k, v)
    changed = with_value(base, key, value)
    before = history(build_controller(name, MODEL, base))
    after = history(build_controller(name, MODEL, changed))
    assert np.abs(after - before).max() > 1e-6 * np.abs(before).max(), key


def test_modifying_what_the_controller_returned_does_not_change_its_state():
    a, b = build_controller("BB+BSMC", MODEL), build_controller("BB+BSMC", MODEL)
    est, ref, tau = INPUTS[3]
    cmd = a.step(est, ref, DT)
    b.step(est, ref, DT)
    for value in (cmd.tau, cmd.velocity, *cmd.internals.values()):
        value[...] = 1e3  # a careless caller scribbles on a's outputs
    est, ref, _ = INPUTS[4]
    x, y = a.step(est, ref, DT, achieved_tau=tau), b.step(est, ref, DT, achieved_tau=tau)
    np.testing.assert_array_equal(x.tau, y.tau)


@pytest.mark.parametrize("batch", [None, 2])
def test_the_held_shape_step_equals_the_shaped_step_and_hands_out_its_block(batch):
    """A step of float64 arrays of the batch shape the laws hold goes to the kernel as it is;
    the same inputs as lists (converted and shaped) give the same numbers, the Command's block
    and row map give the internals, and the row map is the same object at every step."""
    fast, shaped = build_controller("BB+BSMC", MODEL), build_controller("BB+BSMC", MODEL)
    eta, nu = np.array([0.5, 0.2, 0.1]), np.array([0.1, 0.05, 0.02])
    if batch is not None:
        eta, nu = np.tile(eta, (batch, 1)) + 0.1 * np.arange(batch)[:, None], np.tile(nu, (batch, 1))
    rows = None
    for k in range(5):
        t = k * DT
        ref = paper_circle().sample(t)  # one reference row (3,) for the whole batch
        a = fast.step(Estimate(eta, nu, None, t), ref, DT,
                      achieved_tau=None if k == 0 else a.tau)  # noqa: F821 (set by the previous step)
        as_lists = Reference(ref.eta.tolist(), ref.eta_dot.tolist(), ref.eta_ddot.tolist(), t)
        b = shaped.step(Estimate(eta.tolist(), nu.tolist(), None, t), as_lists, DT,
                        achieved_tau=None if k == 0 else b.tau.tolist())  # noqa: F821
        np.testing.assert_array_equal(a.tau, b.tau)
        np.testing.assert_array_equal(a.velocity, b.velocity)
        assert list(a.internals) == list(b.internals)
        assert a.block is not None and a.rows is not None
        for key, value in b.internals.items():
            np.testing.assert_array_equal(a.internals[key], value, err_msg=key)
            np.testing.assert_array_equal(a.block[a.rows[key]], value, err_msg=key)
        assert rows is None or a.rows is rows
        rows = a.rows
    with pytest.raises(ValueError, match="batch shape changed"):  # the held shape is still checked
        fast.step(Estimate(np.zeros((3, 3)), np.zeros((3, 3)), None, 1.0), paper_circle().sample(1.0), DT)
