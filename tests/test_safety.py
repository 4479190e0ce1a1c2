"""The watchdog: each failsafe cause raises at once and clears only when its cause is gone."""

from autopilot.core.safety import FailsafeCause, Geofence, Watchdog

OK = dict(estimate_valid=True, output_finite=True, position=(0.0, 0.0))


def test_stale_state_trips_after_timeout_and_recovers() -> None:
    wd = Watchdog(state_timeout=0.5)
    assert wd.evaluate(local_now=1.0, last_state_local=0.9, **OK) is None
    assert not wd.tripped
    tr = wd.evaluate(local_now=1.5, last_state_local=0.9, **OK)
    assert tr is not None and FailsafeCause.STALE_STATE in tr.raised and wd.tripped
    tr = wd.evaluate(local_now=1.6, last_state_local=1.59, **OK)
    assert tr is not None and FailsafeCause.STALE_STATE in tr.cleared and not wd.tripped
    assert wd.trips == 1


def test_invalid_estimate_and_non_finite_output_trip() -> None:
    wd = Watchdog()
    tr = wd.evaluate(local_now=0.0, last_state_local=0.0, estimate_valid=False,
                     output_finite=False, position=(0.0, 0.0))
    assert tr is not None
    assert tr.active == {FailsafeCause.ESTIMATE_INVALID, FailsafeCause.OUTPUT_NOT_FINITE}


def test_geofence_latches_until_cleared_by_command() -> None:
    wd = Watchdog(geofence=Geofence(True, -10, 10, -10, 10))
    wd.evaluate(local_now=0.0, last_state_local=0.0, estimate_valid=True, output_finite=True,
                position=(11.0, 0.0))
    assert FailsafeCause.GEOFENCE in wd.active
    # Back inside: still latched.
    wd.evaluate(local_now=0.1, last_state_local=0.1, **OK)
    assert FailsafeCause.GEOFENCE in wd.active
    wd.clear_geofence()
    tr = wd.evaluate(local_now=0.2, last_state_local=0.2, **OK)
    assert tr is not None and FailsafeCause.GEOFENCE in tr.cleared and not wd.tripped
    # Clearing while outside does not release it.
    wd.evaluate(local_now=0.3, last_state_local=0.3, estimate_valid=True, output_finite=True,
                position=(0.0, -20.0))
    wd.clear_geofence()
    wd.evaluate(local_now=0.4, last_state_local=0.4, estimate_valid=True, output_finite=True,
                position=(0.0, -20.0))
    assert FailsafeCause.GEOFENCE in wd.active


def test_never_seen_state_is_stale() -> None:
    wd = Watchdog()
    wd.evaluate(local_now=0.0, last_state_local=None, **OK)
    assert wd.active == {FailsafeCause.STALE_STATE}


def test_waiting_for_the_first_state_is_not_counted_as_a_trip() -> None:
    wd = Watchdog()
    wd.evaluate(local_now=0.0, last_state_local=None, **OK)
    wd.evaluate(local_now=0.1, last_state_local=0.1, **OK)
    assert wd.trips == 0 and not wd.tripped
    wd.evaluate(local_now=5.0, last_state_local=0.1, **OK)
    assert wd.trips == 1
