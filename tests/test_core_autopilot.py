"""The autopilot core (``autopilot/core/autopilot.py``): one object, flown offline here exactly as
the service flies it live; every decision, the fed-back achieved wrench, bad input, determinism."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from autopilot.allocation import load_allocator
from autopilot.ardusub.modes import ArduSubMode
from autopilot.control import build_controller, load_gains
from autopilot.core.autopilot import Authority, Autopilot, Health, VehicleRequest
from autopilot.core.mission import Mission
from autopilot.core.modes import Mode
from autopilot.core.output import AllocatedOutput, IdealActuator, build_output_model
from autopilot.core.safety import FailsafeCause
from autopilot.estimation import StateEstimator
from autopilot.estimation.measurements import Measurement, MeasurementKind
from autopilot.guidance.paths import paper_circle
from autopilot.state import Estimate
from autopilot.vehicle import load_vehicle
from sim.runner import run_closed_loop
from sim.schedule import MeasurementSchedule

DT = 0.01


def make_core(vehicle: str = "paper_uuv", law: str = "BB+BSMC", output: str = "ideal",
              estimator: bool = False) -> Autopilot:
    model = load_vehicle(vehicle)
    allocator = None if output == "ideal" else load_allocator(vehicle)
    return Autopilot(build_controller(law, model, load_gains()), Mission(paper_circle()),
                     build_output_model(output, allocator),
                     StateEstimator(model) if estimator else None,
                     authority=Authority(arm_at_start=True, start_mode=int(ArduSubMode.MANUAL)))


def arm(core: Autopilot) -> None:
    """Start as the service does: the core asks for MANUAL and arm, the vehicle obeys."""
    assert [r.action for r in core.start_requests()] == ["set_mode", "arm"]
    core.observe_vehicle(armed=True, mode=int(ArduSubMode.MANUAL))


def at_rest(t: float = 0.0) -> Estimate:
    return Estimate(eta=np.zeros(3), nu=np.zeros(3), t=t)


def test_engages_on_the_first_valid_armed_step_and_flies_the_mission() -> None:
    core = make_core()
    arm(core)
    core.observe_state(at_rest())
    r = core.step(0.0, DT)
    assert r.mode is Mode.ENGAGED and r.transition is not None and r.transition.engage
    assert r.reference is not None and np.allclose(r.reference.eta, paper_circle().sample(0.0).eta)
    assert r.command is not None and np.all(np.isfinite(r.command.tau))
    # the ideal actuator achieves the command exactly, and that is what was sent
    assert np.array_equal(r.setpoint.achieved_tau, r.command.tau)
    assert np.array_equal(r.tau_sent, r.command.tau)
    assert core.mission.t_engage == 0.0


def test_neutral_until_the_vehicle_is_armed() -> None:
    core = make_core(vehicle="bluerov2", output="ardusub-manual")
    core.observe_state(at_rest())
    r = core.step(0.0, DT)
    assert r.mode is Mode.READY and r.command is None
    assert np.array_equal(r.setpoint.achieved_tau, np.zeros(3))
    assert r.setpoint.message is not None and r.setpoint.message.get_type() == "MANUAL_CONTROL"
    assert (r.setpoint.message.x, r.setpoint.message.y, r.setpoint.message.r) == (0, 0, 0)
    arm(core)
    assert core.step(DT, DT).mode is Mode.ENGAGED


def test_pause_and_resume_by_command() -> None:
    core = make_core()
    arm(core)
    core.observe_state(at_rest())
    core.step(0.0, DT)
    assert core.command("pause").accepted
    r = core.step(DT, DT)
    assert r.mode is Mode.PAUSED and r.transition is not None and r.transition.disengage
    assert np.array_equal(r.tau_sent, np.zeros(3))
    assert core.command("resume").accepted
    r = core.step(2 * DT, DT)
    assert r.mode is Mode.ENGAGED and r.transition is not None and r.transition.engage


def test_arm_and_disarm_are_requests_for_the_caller_and_unknown_commands_are_refused() -> None:
    core = make_core()
    reply = core.command("arm")
    assert not reply.accepted and reply.request is None and "no vehicle" in reply.detail
    core.observe_vehicle(armed=False)
    assert core.command("arm").request is VehicleRequest.ARM
    assert core.command("disarm").request is VehicleRequest.DISARM
    reply = core.command("self_destruct")
    assert not reply.accepted and reply.request is None and "unknown" in reply.detail


def test_a_nan_state_is_a_failsafe_with_neutral_output_and_recovers() -> None:
    core = make_core(vehicle="bluerov2", output="ardusub-manual")
    arm(core)
    core.observe_state(at_rest())
    assert core.step(0.0, DT).mode is Mode.ENGAGED
    core.observe_state(Estimate(eta=np.array([np.nan, 0.0, 0.0]), nu=np.zeros(3), t=DT))
    r = core.step(DT, DT)
    assert r.command is None and r.command_error is not None
    assert np.all(np.isfinite(r.setpoint.achieved_tau))
    assert np.array_equal(r.setpoint.achieved_tau, np.zeros(3))
    r = core.step(2 * DT, DT)
    assert r.mode is Mode.FAILSAFE and FailsafeCause.OUTPUT_NOT_FINITE in r.causes
    core.observe_state(at_rest(3 * DT))
    core.step(3 * DT, DT)  # the law is retried on good input: the cause clears next cycle
    r = core.step(4 * DT, DT)
    assert r.mode is Mode.ENGAGED and not r.causes


def test_stale_state_and_lost_link_come_from_the_callers_health() -> None:
    core = make_core()
    arm(core)
    core.observe_state(at_rest())
    assert core.step(0.0, DT, Health(10.0, 10.0, True)).mode is Mode.ENGAGED
    r = core.step(DT, DT, Health(11.0, 10.0, True))
    assert r.mode is Mode.FAILSAFE and FailsafeCause.STALE_STATE in r.causes
    r = core.step(2 * DT, DT, Health(11.1, 11.1, False))
    assert r.causes == {FailsafeCause.LINK_LOST}
    assert core.step(3 * DT, DT, Health(11.2, 11.2, True)).mode is Mode.ENGAGED


def test_a_vehicle_reboot_waits_again_and_restarts_the_mission() -> None:
    core = make_core(estimator=True)
    arm(core)
    for kind, z in ((MeasurementKind.POSITION, [0.0, 0.0]), (MeasurementKind.HEADING, [0.0]),
                    (MeasurementKind.BODY_VELOCITY, [0.0, 0.0]), (MeasurementKind.YAW_RATE, [0.0])):
        core.add_measurement(Measurement(kind, 5.0, np.array(z)))
    r = core.step(5.0, DT)
    assert r.mode is Mode.ENGAGED and core.mission.t_engage == 5.0
    core.vehicle_rebooted()
    r = core.step(0.5, DT)
    assert r.mode is Mode.WAITING and not core.mission.engaged
    assert core.estimator is not None and not core.estimator.valid


def test_stop_is_final_and_neutral() -> None:
    core = make_core()
    arm(core)
    core.observe_state(at_rest())
    core.step(0.0, DT)
    core.stop()
    for k in range(1, 3):
        r = core.step(k * DT, DT)
        assert r.mode is Mode.STOPPED and np.array_equal(r.tau_sent, np.zeros(3))


def test_the_achieved_wrench_is_what_the_message_makes_arduSub_produce() -> None:
    core = make_core(vehicle="bluerov2", output="ardusub-manual")
    arm(core)
    core.observe_state(Estimate(eta=np.array([-3.0, 2.0, 0.4]), nu=np.zeros(3), t=0.0))
    r = core.step(0.0, DT)
    for k in range(1, 50):
        r = core.step(k * DT, DT)
    assert isinstance(core.output, AllocatedOutput)
    msg = r.setpoint.message
    assert msg is not None and msg.get_type() == "MANUAL_CONTROL"
    sticks = np.array([msg.x, msg.y, msg.r]) / 1000.0
    assert np.allclose(np.array(r.setpoint.values), sticks, atol=5e-4 + 1e-12)
    # recompute ArduSub's wrench from the integers on the wire: the RC overrides it makes of them
    # (joystick.cpp, truncated to whole microseconds; autopilot/ardusub/sticks.py), mixed
    stage = core.output.stage
    from autopilot.allocation.ardusub import MixerInputs
    from autopilot.ardusub import sticks as stick_module
    p = stick_module.StickParams(gain=stage.gain)
    forward, lateral, yaw = ((stick_module.axis_pwm(v, p) - 1500) / 400.0 for v in (msg.x, msg.y, msg.r))
    thrusts = stage._thrusts_from_inputs(MixerInputs(yaw=yaw, forward=forward, lateral=lateral))
    assert np.allclose(stage._matrix @ thrusts, r.setpoint.achieved_tau, atol=1e-9)


def test_same_inputs_give_the_same_outputs() -> None:
    def fly() -> list[np.ndarray]:
        core = make_core(vehicle="bluerov2", output="ardusub-manual")
        arm(core)
        out = []
        for k in range(30):
            core.observe_state(Estimate(eta=np.array([0.01 * k, 0.0, 0.0]), nu=np.zeros(3), t=k * DT))
            out.append(core.step(k * DT, DT).setpoint.achieved_tau.copy())
        return out
    a, b = fly(), fly()
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


# --- the offline runner flies the core through a vehicle's real output path ---------------------

def _fly_bluerov2(anti_windup: str, duration: float = 8.0):
    model = load_vehicle("bluerov2")
    gains = copy.deepcopy(load_gains())
    gains["dynamic"]["anti_windup"] = {"mode": anti_windup, "tolerance": 1e-6}
    controller = build_controller("CB+SMC", model, gains)
    output = build_output_model("ardusub-manual", load_allocator("bluerov2"))
    return run_closed_loop(model, controller, paper_circle(), duration, DT, output=output)


def test_saturation_through_the_allocation_exercises_anti_windup() -> None:
    frozen = _fly_bluerov2("conditional")
    free = _fly_bluerov2("off")
    tau_cmd = frozen.internals["tau_cmd"]
    shortfall = np.abs(tau_cmd - frozen.tau)
    saturated = np.any(shortfall > 1e-3 * (1.0 + np.abs(tau_cmd)), axis=-1)
    # CB's speed jump asks for more than four T200s can give: the allocation saturates...
    assert saturated[:100].any(), "the start was expected to saturate the thrusters"
    # ...and the applied wrench is the commanded one scaled down, its direction kept
    k = int(np.argmax(saturated))
    cos = np.dot(tau_cmd[k], frozen.tau[k]) / (np.linalg.norm(tau_cmd[k]) * np.linalg.norm(frozen.tau[k]))
    assert cos > 0.99
    # the conditional anti-windup then freezes the integral where the "off" one winds up
    wound = np.max(np.abs(free.internals["integral"][:300]))
    assert np.max(np.abs(frozen.internals["integral"][:300])) < wound
    increments = np.diff(frozen.internals["integral"], axis=0)
    assert np.any(saturated[:-1, None] & (increments == 0.0))
    assert np.all(np.isfinite(frozen.tau))


def test_the_service_measurement_schedule_feeds_the_estimator_at_stream_rates() -> None:
    sensors = MeasurementSchedule().start()
    state = np.array([1.2345678901, -2.0, 0.3, 0.25, -0.1, 0.05])
    kinds = []
    for k in range(4):
        ms = sensors.measurements(state, k * DT)
        kinds.append(sorted(m.kind.value for m in ms))
        for m in ms:
            if m.kind is MeasurementKind.POSITION:
                assert m.value[0] == np.float32(state[0])  # float32 on the wire, not float64
                assert m.value[0] != state[0]
            if m.kind is MeasurementKind.HEADING:
                assert m.t == pytest.approx(round(k * DT * 1000) / 1000)
    # ATTITUDE at 50 Hz (every 2nd step at 100 Hz), LOCAL_POSITION_NED and ODOMETRY at 25 Hz
    assert kinds[1] == [] and kinds[3] == []
    assert len(kinds[0]) > len(kinds[2]) > 0


def test_an_offline_run_on_the_service_schedule_tracks() -> None:
    model = load_vehicle("bluerov2")
    log = run_closed_loop(model, build_controller("BB+BSMC", model, load_gains()), paper_circle(), 30.0, DT,
                          estimator=StateEstimator(model), schedule=MeasurementSchedule(),
                          output=build_output_model("ardusub-manual", load_allocator("bluerov2")))
    err = np.hypot(*(log.reference[-500:, :2] - log.state[-500:, :2]).T)
    assert float(np.sqrt(np.mean(err ** 2))) < 0.3
    assert not isinstance(IdealActuator(), AllocatedOutput)


# --- the pilot has authority ---------------------------------------------------------------

MANUAL, STABILIZE = int(ArduSubMode.MANUAL), int(ArduSubMode.STABILIZE)


def flying(vehicle: str = "bluerov2", output: str = "ardusub-manual") -> Autopilot:
    core = make_core(vehicle=vehicle, output=output)
    arm(core)
    core.observe_state(at_rest())
    assert core.step(0.0, DT).mode is Mode.ENGAGED
    return core


def test_a_disarm_by_the_pilot_holds_until_an_operator_engage() -> None:
    core = flying()
    core.observe_vehicle(armed=False, mode=MANUAL)
    r = core.step(DT, DT)
    assert r.mode is Mode.HELD and r.transition is not None
    assert r.transition.reason == "disarmed by the pilot" and r.transition.disengage
    assert np.array_equal(r.tau_sent, np.zeros(3))
    # the pilot arms again: still held, the autopilot does not take the vehicle back by itself
    core.observe_vehicle(armed=True, mode=MANUAL)
    for k in range(2, 50):
        assert core.step(k * DT, DT).mode is Mode.HELD
    reply = core.command("engage")
    assert reply.accepted and "released" in reply.detail and reply.request is None
    assert core.step(0.5, DT).mode is Mode.ENGAGED


def test_a_disarm_the_operator_asked_for_is_not_a_takeover() -> None:
    core = flying()
    assert core.command("disarm").request is VehicleRequest.DISARM
    core.observe_vehicle(armed=False, mode=MANUAL)
    r = core.step(DT, DT)
    assert r.mode is Mode.READY and core.hold_reason is None


def test_an_arm_the_autopilot_did_not_send_holds() -> None:
    core = make_core(vehicle="bluerov2", output="ardusub-manual")
    core.observe_state(at_rest())
    core.observe_vehicle(armed=False, mode=MANUAL)  # no start requests: nothing asked
    assert core.step(0.0, DT).mode is Mode.READY
    core.observe_vehicle(armed=True, mode=MANUAL)
    r = core.step(DT, DT)
    assert r.mode is Mode.HELD and r.transition is not None and "armed by someone else" in r.transition.reason


def test_a_vehicle_armed_before_the_autopilot_asked_holds() -> None:
    core = make_core(vehicle="bluerov2", output="ardusub-manual")
    core.observe_state(at_rest())
    core.observe_vehicle(armed=True, mode=MANUAL)
    assert core.step(0.0, DT).mode is Mode.HELD
    core.command("engage")
    assert core.step(DT, DT).mode is Mode.ENGAGED


def test_a_mode_change_by_the_pilot_holds_and_the_output_flies_only_in_its_modes() -> None:
    core = flying()
    core.observe_vehicle(armed=True, mode=STABILIZE)
    r = core.step(DT, DT)
    assert r.mode is Mode.HELD and r.transition is not None and "STABILIZE" in r.transition.reason
    core.command("engage")
    r = core.step(2 * DT, DT)  # released, but MANUAL_CONTROL means other things in STABILIZE
    assert r.mode is Mode.READY and r.transition is not None
    assert "ardusub-manual flies in MANUAL only" in r.transition.reason
    assert np.array_equal(r.tau_sent, np.zeros(3))


def test_passthrough_flies_in_any_mode() -> None:
    model = load_vehicle("bluerov2")
    output = build_output_model("ardusub-passthrough", load_allocator("bluerov2"),
                                channels=(9, 10, 11, 12, 13, 14))
    core = Autopilot(build_controller("BB+BSMC", model, load_gains()), Mission(paper_circle()), output,
                     authority=Authority(arm_at_start=True))
    core.start_requests()
    core.observe_vehicle(armed=True, mode=STABILIZE)
    core.observe_state(at_rest())
    assert core.step(0.0, DT).mode is Mode.ENGAGED


def test_stick_input_beyond_the_dead_band_hands_control_to_the_pilot() -> None:
    core = flying()
    assert not core.observe_pilot_input((0.02, -0.03, 0.0, 0.01))
    assert core.step(DT, DT).mode is Mode.ENGAGED
    assert core.observe_pilot_input((0.0, 0.4, 0.0, 0.0))
    r = core.step(2 * DT, DT)
    assert r.mode is Mode.HELD and r.transition is not None and r.transition.reason == "pilot stick input"


def test_the_start_requests_are_made_once_and_a_reboot_asks_for_nothing() -> None:
    core = flying()
    assert core.start_requests()  # the shell calls it once; asking again is the caller's choice
    core.vehicle_rebooted()
    core.observe_vehicle(armed=False, mode=MANUAL)  # a rebooted ArduSub comes back disarmed
    core.observe_state(at_rest(DT))
    assert core.step(DT, DT).mode is Mode.WAITING  # the reboot's own cycle
    for k in range(2, 20):
        r = core.step(k * DT, DT)
        assert r.mode is Mode.READY  # not held (the restart was not the pilot), never re-armed
    assert core.hold_reason is None
    core.observe_vehicle(armed=True, mode=MANUAL)  # the pilot arms the restarted vehicle
    assert core.step(0.3, DT).mode is Mode.HELD
    assert core.hold_reason == "armed by someone else"


def test_a_requested_change_that_never_shows_expires() -> None:
    core = make_core(vehicle="bluerov2", output="ardusub-manual")
    core.start_requests()
    for _ in range(Authority().expect_heartbeats + 1):
        core.observe_vehicle(armed=False, mode=MANUAL)  # the vehicle refused to arm
    core.observe_vehicle(armed=True, mode=MANUAL)  # later, someone else arms it
    assert core.hold_reason == "armed by someone else"


@pytest.mark.parametrize("change, expected", [
    ("none", Mode.ENGAGED), ("pause", Mode.PAUSED), ("disarm", Mode.HELD), ("mode", Mode.HELD),
    ("stale", Mode.FAILSAFE), ("no_estimate", Mode.FAILSAFE), ("stop", Mode.STOPPED),
    ("reboot", Mode.WAITING), ("sticks", Mode.HELD), ("rates", Mode.FAILSAFE)])
def test_the_engaged_short_path_decides_as_the_mode_table(change: str, expected: Mode) -> None:
    """While engaged with nothing changed, a step takes the short path (no ModeInputs built);
    any one change from there is decided by the table (``ModeMachine.decide``) as before."""
    from autopilot.core.modes import ModeInputs
    core = make_core(output="ardusub-manual", vehicle="bluerov2")
    arm(core)
    for k in range(3):
        core.observe_state(at_rest(k * DT))
        r = core.step(k * DT, DT, Health(k * DT, k * DT))
        assert r.mode is Mode.ENGAGED and (k == 0) == (r.transition is not None)
    assert core.modes.decide(ModeInputs(estimate_valid=True)) == (Mode.ENGAGED, "armed, estimate valid, "
                                                                              "no failsafe")
    t = 3 * DT
    health = Health(t, t)
    core.observe_state(at_rest(t))
    if change == "pause":
        core.command("pause")
    elif change == "disarm":
        core.observe_vehicle(armed=False, mode=int(ArduSubMode.MANUAL))
    elif change == "mode":
        core.observe_vehicle(armed=True, mode=int(ArduSubMode.STABILIZE))
    elif change == "stale":
        health = Health(t, t - 1.0)
    elif change == "no_estimate":
        core.observe_state(None)  # type: ignore[arg-type]
    elif change == "stop":
        core.stop()
    elif change == "reboot":
        core.vehicle_rebooted()
    elif change == "sticks":
        core.observe_pilot_input((0.5, 0.0, 0.0, 0.0))
    elif change == "rates":
        health = Health(t, t, True, rates_ok=False)
    r = core.step(t, DT, health)
    assert r.mode is expected
    assert (r.transition is None) == (expected is Mode.ENGAGED)
    assert r.engaged == (expected is Mode.ENGAGED)
    if expected is not Mode.ENGAGED:
        assert np.array_equal(r.setpoint.achieved_tau, np.zeros(3))
