"""The service's watchdog: decides, each control cycle, whether thrust must be neutral.

Causes (``FailsafeCause``): no fresh state for ``state_timeout`` s of local time, an estimator
that is not valid, a controller output that is not finite, the vehicle outside the geofence, its
link lost, a measurement stream below the rate the estimator needs (the caller measures the
rates: ``rates_ok``). A disarmed vehicle is not a cause: the mode machine handles it.
Each cause clears when its condition is gone, except the geofence, which latches until
``clear_geofence()`` is called (on command). Pure: times are passed in; no clock is read here.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class FailsafeCause(enum.Enum):
    """Why the watchdog holds thrust neutral (one value per active condition)."""

    STALE_STATE = "stale_state"
    ESTIMATE_INVALID = "estimate_invalid"
    OUTPUT_NOT_FINITE = "output_not_finite"
    GEOFENCE = "geofence"
    LINK_LOST = "link_lost"
    MEASUREMENT_RATE_LOW = "measurement_rate_low"


@dataclass(frozen=True)
class Geofence:
    """An axis-aligned box in NED (m), or disabled when ``enabled`` is False."""

    enabled: bool = False
    x_min: float = -np.inf
    x_max: float = np.inf
    y_min: float = -np.inf
    y_max: float = np.inf

    def contains(self, x: float, y: float) -> bool:
        """True if the NED position (x north, y east; m) is inside the box (always, if disabled)."""
        if not self.enabled:
            return True
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max


@dataclass(frozen=True)
class Transition:
    """A change of the failsafe state: which causes became active and which cleared."""

    raised: frozenset[FailsafeCause]
    cleared: frozenset[FailsafeCause]
    active: frozenset[FailsafeCause]


class Watchdog:
    """``trips`` counts how often the failsafe was entered after having been clear once (the
    wait for the first state at start-up is not a trip)."""

    def __init__(self, state_timeout: float = 0.5, geofence: Geofence | None = None) -> None:
        if not state_timeout > 0:
            raise ValueError("state_timeout must be > 0 s")
        self.state_timeout = state_timeout
        self.geofence = geofence or Geofence()
        self._active: frozenset[FailsafeCause] = frozenset()
        self._geofence_latched = False
        self._was_clear = False
        self.trips = 0

    @property
    def active(self) -> frozenset[FailsafeCause]:
        """The causes active after the last ``evaluate``."""
        return self._active

    @property
    def tripped(self) -> bool:
        """True while any cause is active (thrust must be neutral)."""
        return bool(self._active)

    def clear_geofence(self) -> None:
        """Operator command: release the latched geofence failsafe (re-raised if still outside)."""
        self._geofence_latched = False

    def evaluate(self, *, local_now: float, last_state_local: float | None, estimate_valid: bool,
                 output_finite: bool, position: tuple[float, float] | None,
                 link_alive: bool = True, rates_ok: bool = True) -> Transition | None:
        """Update the state for this cycle; return the Transition if anything changed.

        ``local_now`` and ``last_state_local`` are local monotonic times (s) passed in by the
        caller; ``position`` is the NED (x, y) in m, or None when unknown."""
        stale = last_state_local is None or local_now - last_state_local > self.state_timeout
        if position is not None and not self.geofence.contains(*position):
            self._geofence_latched = True
        if not (stale or not estimate_valid or not output_finite or not link_alive or not rates_ok
                or self._geofence_latched) and not self._active:
            self._was_clear = True  # the common cycle: clear before, clear now, nothing changed
            return None
        causes: set[FailsafeCause] = set()
        if stale:
            causes.add(FailsafeCause.STALE_STATE)
        if not estimate_valid:
            causes.add(FailsafeCause.ESTIMATE_INVALID)
        if not output_finite:
            causes.add(FailsafeCause.OUTPUT_NOT_FINITE)
        if not link_alive:
            causes.add(FailsafeCause.LINK_LOST)
        if not rates_ok:
            causes.add(FailsafeCause.MEASUREMENT_RATE_LOW)
        if self._geofence_latched:
            causes.add(FailsafeCause.GEOFENCE)
        raised = causes - self._active
        cleared = self._active - causes
        if not raised and not cleared:
            self._was_clear = self._was_clear or not causes
            return None
        if raised and not self._active and self._was_clear:
            self.trips += 1
        active = frozenset(causes)
        self._active = active
        self._was_clear = self._was_clear or not causes
        return Transition(frozenset(raised), frozenset(cleared), active)
