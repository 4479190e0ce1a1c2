"""The core's mode machine: every row of the transition table in ``autopilot/core/modes.py``,
from every mode it applies to, one test per transition."""

from __future__ import annotations

import pytest

from autopilot.core.modes import Mode, ModeInputs, ModeMachine

FLYING = ModeInputs(estimate_valid=True, failsafe=False, armed=True)


def machine_in(mode: Mode) -> ModeMachine:
    """A machine brought to ``mode`` the way a real run gets there (through its inputs)."""
    m = ModeMachine()
    if mode is Mode.WAITING:
        return m
    if mode is Mode.STOPPED:
        m.step(ModeInputs(estimate_valid=False, stopped=True))
        return m
    m.step(FLYING)
    assert m.mode is Mode.ENGAGED
    steps = {Mode.ENGAGED: FLYING,
             Mode.READY: ModeInputs(estimate_valid=True, armed=False),
             Mode.PAUSED: ModeInputs(estimate_valid=True, armed=True, paused=True),
             Mode.FAILSAFE: ModeInputs(estimate_valid=True, failsafe=True)}
    m.step(steps[mode])
    assert m.mode is mode
    return m


def test_start_waits_for_a_valid_estimate() -> None:
    m = ModeMachine()
    assert m.mode is Mode.WAITING
    assert m.step(ModeInputs(estimate_valid=False)) is None
    assert m.mode is Mode.WAITING


def test_start_up_causes_are_a_wait_not_a_failsafe() -> None:
    m = ModeMachine()
    assert m.step(ModeInputs(estimate_valid=False, failsafe=True)) is None
    assert m.mode is Mode.WAITING


def test_waiting_to_ready_when_valid_but_disarmed() -> None:
    m = ModeMachine()
    tr = m.step(ModeInputs(estimate_valid=True, armed=False))
    assert tr is not None and (tr.source, tr.target) == (Mode.WAITING, Mode.READY)
    assert not tr.engage and not tr.disengage


def test_waiting_to_engaged_when_valid_and_armed() -> None:
    tr = ModeMachine().step(FLYING)
    assert tr is not None and (tr.source, tr.target) == (Mode.WAITING, Mode.ENGAGED) and tr.engage


def test_waiting_to_paused_when_paused_before_engage() -> None:
    tr = ModeMachine().step(ModeInputs(estimate_valid=True, paused=True))
    assert tr is not None and tr.target is Mode.PAUSED and not tr.engage


def test_ready_to_engaged_when_armed() -> None:
    m = machine_in(Mode.READY)
    tr = m.step(FLYING)
    assert tr is not None and (tr.source, tr.target) == (Mode.READY, Mode.ENGAGED) and tr.engage


def test_engaged_to_ready_on_disarm() -> None:
    m = machine_in(Mode.ENGAGED)
    tr = m.step(ModeInputs(estimate_valid=True, armed=False))
    assert tr is not None and (tr.source, tr.target) == (Mode.ENGAGED, Mode.READY)
    assert tr.disengage and tr.reason == "vehicle disarmed"


def test_engaged_to_paused_and_back_re_engages() -> None:
    m = machine_in(Mode.ENGAGED)
    tr = m.step(ModeInputs(estimate_valid=True, paused=True))
    assert tr is not None and (tr.source, tr.target) == (Mode.ENGAGED, Mode.PAUSED) and tr.disengage
    tr = m.step(FLYING)
    assert tr is not None and (tr.source, tr.target) == (Mode.PAUSED, Mode.ENGAGED) and tr.engage


def test_paused_to_ready_on_resume_while_disarmed() -> None:
    m = machine_in(Mode.PAUSED)
    tr = m.step(ModeInputs(estimate_valid=True, armed=False))
    assert tr is not None and (tr.source, tr.target) == (Mode.PAUSED, Mode.READY)


@pytest.mark.parametrize("source", [Mode.READY, Mode.ENGAGED, Mode.PAUSED])
def test_a_cause_after_being_clear_is_a_failsafe(source: Mode) -> None:
    m = machine_in(source)
    tr = m.step(ModeInputs(estimate_valid=True, failsafe=True, armed=True, paused=source is Mode.PAUSED))
    assert tr is not None and (tr.source, tr.target) == (source, Mode.FAILSAFE)


def test_failsafe_outranks_pause_and_disarm() -> None:
    m = machine_in(Mode.ENGAGED)
    tr = m.step(ModeInputs(estimate_valid=False, failsafe=True, armed=False, paused=True))
    assert tr is not None and tr.target is Mode.FAILSAFE


def test_failsafe_holds_while_any_cause_is_active() -> None:
    m = machine_in(Mode.FAILSAFE)
    assert m.step(ModeInputs(estimate_valid=True, failsafe=True)) is None
    assert m.mode is Mode.FAILSAFE


def test_failsafe_clears_to_engaged_with_a_reset() -> None:
    m = machine_in(Mode.FAILSAFE)
    tr = m.step(FLYING)
    assert tr is not None and (tr.source, tr.target) == (Mode.FAILSAFE, Mode.ENGAGED) and tr.engage


def test_failsafe_clears_to_ready_when_disarmed() -> None:
    m = machine_in(Mode.FAILSAFE)
    tr = m.step(ModeInputs(estimate_valid=True, armed=False))
    assert tr is not None and tr.target is Mode.READY


def test_failsafe_clears_to_paused_when_paused() -> None:
    m = machine_in(Mode.FAILSAFE)
    tr = m.step(ModeInputs(estimate_valid=True, paused=True))
    assert tr is not None and tr.target is Mode.PAUSED


@pytest.mark.parametrize("source", [Mode.READY, Mode.ENGAGED, Mode.PAUSED])
def test_losing_the_estimate_without_a_watchdog_cause_waits(source: Mode) -> None:
    m = machine_in(source)
    tr = m.step(ModeInputs(estimate_valid=False, paused=source is Mode.PAUSED))
    assert tr is not None and (tr.source, tr.target) == (source, Mode.WAITING)


@pytest.mark.parametrize("source", [Mode.READY, Mode.ENGAGED, Mode.PAUSED, Mode.FAILSAFE])
def test_a_reboot_goes_back_to_waiting_and_its_causes_are_a_wait(source: Mode) -> None:
    m = machine_in(source)
    tr = m.step(ModeInputs(estimate_valid=False, failsafe=True, rebooted=True))
    assert tr is not None and (tr.source, tr.target) == (source, Mode.WAITING)
    # After the reboot the start-up causes are a wait again, not a failsafe.
    assert m.step(ModeInputs(estimate_valid=False, failsafe=True)) is None
    assert m.mode is Mode.WAITING


@pytest.mark.parametrize("source", [Mode.WAITING, Mode.READY, Mode.ENGAGED, Mode.PAUSED, Mode.FAILSAFE])
def test_stop_from_every_mode(source: Mode) -> None:
    m = machine_in(source)
    tr = m.step(ModeInputs(estimate_valid=True, armed=True, stopped=True))
    assert tr is not None and (tr.source, tr.target) == (source, Mode.STOPPED)
    assert tr.disengage == (source is Mode.ENGAGED)


def test_stopped_is_absorbing() -> None:
    m = machine_in(Mode.STOPPED)
    assert m.step(FLYING) is None
    assert m.mode is Mode.STOPPED


def test_same_inputs_same_answers() -> None:
    seq = [ModeInputs(estimate_valid=False), FLYING, ModeInputs(estimate_valid=True, failsafe=True),
           FLYING, ModeInputs(estimate_valid=True, armed=False)]
    runs = []
    for _ in range(2):
        m = ModeMachine()
        runs.append([(m.step(i), m.mode) for i in seq])
    assert runs[0] == runs[1]
    assert [mode for _, mode in runs[0]] == [Mode.WAITING, Mode.ENGAGED, Mode.FAILSAFE, Mode.ENGAGED,
                                              Mode.READY]


@pytest.mark.parametrize("source", [Mode.WAITING, Mode.READY, Mode.ENGAGED, Mode.PAUSED, Mode.FAILSAFE])
def test_held_by_the_pilot_from_every_mode(source: Mode) -> None:
    m = machine_in(source)
    tr = m.step(ModeInputs(estimate_valid=True, armed=True, held=True, detail="disarmed by the pilot"))
    assert tr is not None and (tr.source, tr.target) == (source, Mode.HELD)
    assert tr.reason == "disarmed by the pilot"


def test_held_outranks_the_watchdog_and_stays_until_released() -> None:
    m = machine_in(Mode.ENGAGED)
    m.step(ModeInputs(estimate_valid=True, held=True))
    assert m.step(ModeInputs(estimate_valid=False, failsafe=True, held=True)) is None
    assert m.mode is Mode.HELD
    tr = m.step(FLYING)
    assert tr is not None and (tr.source, tr.target) == (Mode.HELD, Mode.ENGAGED) and tr.engage


def test_a_vehicle_in_the_wrong_mode_is_ready_not_engaged() -> None:
    m = machine_in(Mode.ENGAGED)
    tr = m.step(ModeInputs(estimate_valid=True, armed=True, vehicle_mode_ok=False,
                           detail="vehicle in STABILIZE"))
    assert tr is not None and (tr.source, tr.target) == (Mode.ENGAGED, Mode.READY)
    assert tr.reason == "vehicle in STABILIZE" and tr.disengage
