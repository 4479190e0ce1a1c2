"""The autopilot's mode: an explicit state machine that makes the engage decisions.

The machine is stepped once per control cycle by :class:`autopilot.core.Autopilot` with the
cycle's :class:`ModeInputs`; it returns the new mode and the transition taken, if any. It holds
no other state and reads no clock: the same inputs from the same mode give the same answer.

Modes:

- ``WAITING``: no usable state yet (start-up, or after a vehicle reboot): neutral output.
- ``READY``: the estimate is valid and every watchdog cause is clear, but the vehicle is not
  armed: neutral output.
- ``ENGAGED``: the law flies the mission; the only mode that sends a non-neutral setpoint.
- ``HELD``: the pilot acted (a disarm, an arm or a mode change the autopilot did not ask for, or
  stick input): neutral output, and held until an operator ``engage`` (or ``resume``). The pilot
  has authority: the autopilot steps back and says why.
- ``PAUSED``: the operator paused: neutral output until ``resume``.
- ``FAILSAFE``: a watchdog cause (``autopilot.core.safety``) is active after the machine had
  been clear once: neutral output until every cause is gone.
- ``STOPPED``: the autopilot was stopped (shutdown): neutral output for good.

Transition table (first matching row wins, evaluated from every mode but ``STOPPED``):

==========================================  ==============================================
condition (ModeInputs)                      next mode
==========================================  ==============================================
``stopped``                                 ``STOPPED`` (absorbing: no way out)
``rebooted``                                ``WAITING`` (the estimate and mission restart)
``held``                                    ``HELD`` (the reason: what the pilot did)
``failsafe`` and the machine was clear once ``FAILSAFE``
``failsafe`` (never clear yet) or not       ``WAITING``
``estimate_valid``
``paused``                                  ``PAUSED``
not ``armed``                               ``READY``
not ``vehicle_mode_ok``                     ``READY`` (the output kind does not fly in the
                                            vehicle's mode; the reason names both)
otherwise                                   ``ENGAGED``
==========================================  ==============================================

The pilot's hold outranks the watchdog: a held autopilot flies nothing whatever the causes, and
saying "held" tells the operator what to do (``engage``); the causes are still reported.
"Clear once" means the machine has been in ``READY``, ``ENGAGED``, ``HELD`` or ``PAUSED``: the causes
active while waiting for the first state at start-up (stale state, invalid estimate) are a
wait, not a trip. A vehicle reboot starts the wait again. Entering ``ENGAGED`` resets the law
(soft start again) and, on the first engage of a mission, starts the mission; the transition
says so with ``engage`` and ``first_engage`` so the caller can act and report.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

COMMANDS = ("pause", "resume", "engage", "clear_geofence", "arm", "disarm")
"""The operator commands ``Autopilot.command`` understands (here, beside the mode logic they
drive, so that the telemetry schema can name them without importing the core)."""


class Mode(enum.Enum):
    """The autopilot's mode (module docstring); the value is the name used on the wire."""

    WAITING = "waiting"
    READY = "ready"
    ENGAGED = "engaged"
    HELD = "held"
    PAUSED = "paused"
    FAILSAFE = "failsafe"
    STOPPED = "stopped"


@dataclass(frozen=True)
class ModeInputs:
    """What the machine decides from, for one cycle (all explicit, nothing read elsewhere).

    - ``estimate_valid``: the state estimate exists and is usable at the cycle's time;
    - ``failsafe``: some watchdog cause is active (``Watchdog.tripped``);
    - ``armed``: the vehicle reports itself armed (HEARTBEAT base_mode; offline: True);
    - ``paused``: the operator's pause is in force;
    - ``held``: the pilot took over (``detail`` says how) and no operator ``engage`` came since;
    - ``vehicle_mode_ok``: the vehicle's flight mode is one the output kind flies in (``detail``
      says why not);
    - ``rebooted``: the vehicle restarted since the previous cycle;
    - ``stopped``: the autopilot is being stopped.
    """

    estimate_valid: bool
    failsafe: bool = False
    armed: bool = True
    paused: bool = False
    held: bool = False
    vehicle_mode_ok: bool = True
    rebooted: bool = False
    stopped: bool = False
    detail: str = ""


@dataclass(frozen=True)
class ModeTransition:
    """A change of mode: from, to, and why (a short reason for logs and events)."""

    source: Mode
    target: Mode
    reason: str

    @property
    def engage(self) -> bool:
        """The law starts (or restarts) flying: reset it, soft start again."""
        return self.target is Mode.ENGAGED

    @property
    def disengage(self) -> bool:
        """The law stops flying: the output goes neutral."""
        return self.source is Mode.ENGAGED


_CLEAR_MODES = frozenset({Mode.READY, Mode.ENGAGED, Mode.HELD, Mode.PAUSED})


class ModeMachine:
    """The mode and whether the machine has been clear once (the table in the module docstring)."""

    def __init__(self) -> None:
        self.mode = Mode.WAITING
        self.was_clear = False

    def decide(self, inputs: ModeInputs) -> tuple[Mode, str]:
        """The mode the table gives for ``inputs`` from the current mode, and the reason."""
        if self.mode is Mode.STOPPED or inputs.stopped:
            return Mode.STOPPED, "stopped"
        if inputs.rebooted:
            return Mode.WAITING, "vehicle rebooted"
        if inputs.held:
            return Mode.HELD, inputs.detail or "held by the pilot"
        if inputs.failsafe:
            if self.was_clear:
                return Mode.FAILSAFE, "failsafe"
            return Mode.WAITING, "waiting for state"
        if not inputs.estimate_valid:
            return Mode.WAITING, "no valid estimate"
        if inputs.paused:
            return Mode.PAUSED, "paused by operator"
        if not inputs.armed:
            return Mode.READY, "vehicle disarmed"
        if not inputs.vehicle_mode_ok:
            return Mode.READY, inputs.detail or "the vehicle's mode is not one the output flies in"
        return Mode.ENGAGED, "armed, estimate valid, no failsafe"

    def step(self, inputs: ModeInputs) -> ModeTransition | None:
        """Apply one cycle's inputs; the transition taken, or None if the mode is unchanged."""
        target, reason = self.decide(inputs)
        if inputs.rebooted:
            self.was_clear = False
        source = self.mode
        self.mode = target
        if target in _CLEAR_MODES:
            self.was_clear = True
        if target is source:
            return None
        return ModeTransition(source, target, reason)
