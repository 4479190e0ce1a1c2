"""The vehicle's clock as seen from the companion: maps local monotonic time to vehicle time.

The service runs its control loop on the vehicle's clock (the MAVLink ``time_boot_ms`` /
``time_usec`` stamps), not on the wall clock, so that a SITL vehicle running faster than real
time gives the same result. Each received time stamp is a sample ``(local, vehicle)``; the rate
(vehicle seconds per local second: 1 for a real vehicle, the ``--speed`` factor for SITL) is a
fit over a sliding window that is insensitive to queueing: a stamp can only arrive *late*
(network, a busy receiver), never early, so the fit follows the upper envelope of the samples
(vehicle time against local time): the rate is the slope between the least-delayed sample of the
window's first third and that of its last third, and the offset puts the line through the
least-delayed sample of the window. A busy companion therefore does not slow its own view of
the vehicle's clock. Local times are passed in explicitly; there is no hidden clock here.

No single packet moves this clock far (an unsigned link lets anyone stamp a packet):

- a stamp further ahead than the local clock allows (the newest stamp plus the elapsed local
  time at the fitted rate, or at ``max_rate`` before the fit, plus ``forward_slack``) is
  rejected and counted (``rejected_future``);
- a stamp far behind the newest (``reboot_jump``, or any stamp behind it after ``silence`` s of
  no stamps) only makes a reboot *candidate*. It becomes a reboot when ``reboot_confirm`` more
  stamps follow it consistently (in order, as fast as the local clock allows) with no stamp of
  the old timeline among them; one old-timeline stamp drops the candidate (counted in
  ``reboots_refuted``). A real reboot stops the old timeline; a spoofed stamp does not.

:meth:`observe` says what became of each stamp (:class:`ClockVerdict`), so the caller can drop
the measurements of a rejected or unconfirmed stamp too.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

import numpy as np


class ClockVerdict(enum.Enum):
    """What :meth:`VehicleClock.observe` did with a stamp."""

    ACCEPTED = "accepted"
    REORDERED = "reordered"   # slightly behind the newest: ignored by the clock
    FUTURE = "future"         # further ahead than the local clock allows: rejected
    CANDIDATE = "candidate"   # on a new timeline, not confirmed yet: held back
    REBOOT = "reboot"         # a confirmed reboot: the clock restarted on this stamp
    INVALID = "invalid"       # not finite

@dataclass(frozen=True)
class ClockSample:
    """One received stamp: local monotonic time and vehicle time of the same instant (s)."""

    local: float
    vehicle: float


class VehicleClock:
    """Fit of vehicle time (s) against local monotonic time (s).

    ``window`` (s, local) of samples fitted; ``min_samples`` before the rate is fitted;
    ``nominal_rate`` (vehicle s per local s) until then; a stamp ``reboot_jump`` s behind the
    newest is a vehicle reboot candidate, confirmed by ``reboot_confirm`` consistent stamps;
    ``max_lead`` (s, vehicle) bounds the extrapolation ahead of the newest stamp;
    ``refit_interval`` (s, local) between fits; ``silence`` (s, local) without stamps after which
    a stamp behind the newest is a reboot candidate; ``max_rate`` (vehicle s per local s) the
    fastest clock believed before the fit; ``forward_slack`` (s, vehicle) how far ahead of the
    local clock's prediction a stamp may be.
    """

    def __init__(self, window: float = 3.0, min_samples: int = 8, nominal_rate: float = 1.0,
                 reboot_jump: float = 2.0, max_lead: float = 1.0, refit_interval: float = 0.2,
                 silence: float = 1.0, reboot_confirm: int = 5, max_rate: float = 50.0,
                 forward_slack: float = 0.5) -> None:
        if window <= 0 or min_samples < 2 or nominal_rate <= 0:
            raise ValueError("window > 0, min_samples >= 2 and nominal_rate > 0 are required")
        self.window = window
        self.min_samples = min_samples
        self.nominal_rate = nominal_rate
        self.reboot_jump = reboot_jump
        self.max_lead = max_lead
        self.refit_interval = refit_interval
        self.silence = silence
        self.reboot_confirm = reboot_confirm
        self.max_rate = max_rate
        self.forward_slack = forward_slack
        self.rejected_future = 0
        self.reboots_refuted = 0
        self._candidate: list[ClockSample] = []
        self._last_fit = -float("inf")
        # the window's samples as two float deques (local s, vehicle s): the fit takes them as
        # arrays; the newest also as a ClockSample
        self._locals: deque[float] = deque()
        self._vehicles: deque[float] = deque()
        self._latest: ClockSample | None = None
        self._rate = nominal_rate
        self._fitted = False
        self._offset = 0.0
        self.resets = 0
        self.reboots = 0

    @property
    def synced(self) -> bool:
        """True once a stamp has been received (since the last reset)."""
        return self._latest is not None

    @property
    def fitted(self) -> bool:
        """True once the rate has been fitted from enough stamps (since the last reset)."""
        return self._fitted

    @property
    def rate(self) -> float:
        """Vehicle seconds per local second (the SITL speed factor)."""
        return self._rate

    @property
    def latest(self) -> ClockSample | None:
        """The newest sample kept, or None."""
        return self._latest

    def reset(self, reboot: bool = False) -> None:
        """Forget the fit (``resets`` counts it); ``reboot`` also counts a vehicle restart."""
        self.reboots += int(reboot)
        self._locals.clear()
        self._vehicles.clear()
        self._latest = None
        self._rate = self.nominal_rate
        self._fitted = False
        self._last_fit = -float("inf")
        self.resets += 1

    def add(self, local: float, vehicle: float) -> bool:
        """:meth:`observe`, True when the stamp was taken (accepted, or a confirmed reboot)."""
        return self.observe(local, vehicle) in (ClockVerdict.ACCEPTED, ClockVerdict.REBOOT)

    def _reachable(self, last: ClockSample, local: float, vehicle: float) -> bool:
        """``vehicle`` is no further ahead of ``last`` than the local clock allows."""
        rate = self._rate * 1.5 if self._fitted else self.max_rate
        return vehicle - last.vehicle <= rate * max(0.0, local - last.local) + self.forward_slack

    def observe(self, local: float, vehicle: float) -> ClockVerdict:
        """Take a stamp (local, vehicle: s) or say why not (module docstring).

        A stamp far behind the newest one (more than ``reboot_jump`` s), or any stamp behind it
        after ``silence`` s without stamps, starts a reboot candidate; confirmed, it is a vehicle
        restart (``reboots``). A stamp after such a silence that is not behind starts the fit
        again (the link may have been down: the old stamps no longer describe the clock).
        """
        if not (math.isfinite(local) and math.isfinite(vehicle)):
            return ClockVerdict.INVALID
        last = self.latest
        if last is None:
            self._append(local, vehicle)
            return ClockVerdict.ACCEPTED
        if self._candidate:
            verdict = self._candidate_stamp(last, local, vehicle)
            if verdict is not None:
                return verdict
        silent = local - last.local > self.silence
        if vehicle < last.vehicle - self.reboot_jump or (silent and vehicle < last.vehicle):
            self._candidate = [ClockSample(local, vehicle)]
            return self._confirm_if_enough()
        if not self._reachable(last, local, vehicle):
            self.rejected_future += 1
            return ClockVerdict.FUTURE
        if silent:
            self.reset()
        elif vehicle < last.vehicle:
            return ClockVerdict.REORDERED
        self._append(local, vehicle)
        return ClockVerdict.ACCEPTED

    def _candidate_stamp(self, last: ClockSample, local: float, vehicle: float) -> ClockVerdict | None:
        """A stamp while a reboot candidate is open: it extends the candidate, refutes it (a
        stamp of the old timeline), or is neither (None: handle it normally)."""
        head = self._candidate[-1]
        if head.vehicle <= vehicle and self._reachable(head, local, vehicle) and vehicle < last.vehicle:
            self._candidate.append(ClockSample(local, vehicle))
            return self._confirm_if_enough()
        if vehicle >= last.vehicle - self.reboot_jump and self._reachable(last, local, vehicle):
            self.reboots_refuted += 1
            self._candidate = []
            return None
        return ClockVerdict.CANDIDATE

    def _confirm_if_enough(self) -> ClockVerdict:
        if len(self._candidate) <= self.reboot_confirm:
            return ClockVerdict.CANDIDATE
        stamps, self._candidate = self._candidate, []
        self.reset(reboot=True)
        for s in stamps:
            self._append(s.local, s.vehicle)
        return ClockVerdict.REBOOT

    def _append(self, local: float, vehicle: float) -> None:
        locals_, vehicles = self._locals, self._vehicles
        locals_.append(local)
        vehicles.append(vehicle)
        self._latest = ClockSample(local, vehicle)
        while local - locals_[0] > self.window:
            locals_.popleft()
            vehicles.popleft()
        # The fit is O(window samples): refit a few times a second, not on every stamp (the
        # newest stamp anchors the mapped time in between).
        if not self._fitted or local - self._last_fit >= self.refit_interval:
            self._fit()
            if self._fitted:
                self._last_fit = local

    def _fit(self) -> None:
        n = len(self._locals)
        if n < self.min_samples:
            return
        span = self._locals[-1] - self._locals[0]
        if span < 0.2 * self.window:
            return
        # The fit runs on the path from a state datagram to its cycle, a few times a second, over
        # a few hundred samples: arrays, not a Python loop per sample (57 -> 27 us warm, several
        # times either beside the SITL; issue 12).
        rate = self._rate
        local = np.fromiter(self._locals, dtype=float, count=n)
        vehicle = np.fromiter(self._vehicles, dtype=float, count=n)
        third = max(1, n // 3)
        last_third = n - third
        for _ in range(2):  # the least-delayed samples depend on the rate: refine once
            lead = vehicle - rate * local
            a = int(np.argmax(lead[:third]))
            b = last_third + int(np.argmax(lead[last_third:]))
            la, va, lb, vb = float(local[a]), float(vehicle[a]), float(local[b]), float(vehicle[b])
            if lb - la < 0.1 * span or vb <= va:
                return
            rate = (vb - va) / (lb - la)
        self._rate = rate
        self._fitted = True
        self._offset = float(np.max(vehicle - rate * local))

    def vehicle_time(self, local: float) -> float:
        """Vehicle time (s) at local time ``local``: the fitted line, never behind the newest stamp
        extrapolated at the fitted rate and never more than ``max_lead`` s (vehicle time) ahead
        of it, so a fit that is briefly off cannot run the loop ahead of the vehicle."""
        last = self.latest
        if last is None:
            raise RuntimeError("vehicle clock has no time stamp yet")
        newest = last.vehicle + self._rate * (local - last.local)
        if not self._fitted:
            return newest
        line = self._offset + self._rate * local
        return min(max(newest, line), newest + self.max_lead)

    def local_time(self, vehicle: float) -> float:
        """Local time at which the vehicle clock reads ``vehicle`` (for sleeping to a deadline)."""
        last = self.latest
        if last is None:
            raise RuntimeError("vehicle clock has no time stamp yet")
        newest = last.local + (vehicle - last.vehicle) / self._rate
        if not self._fitted:
            return newest
        line = (vehicle - self._offset) / self._rate
        return max(min(newest, line), newest - self.max_lead / self._rate)
