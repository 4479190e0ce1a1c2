"""The vehicle clock: rate and offset recovered from time stamps, reboots, bad stamps."""

import numpy as np
import pytest

from autopilot.service.vehicle_clock import ClockVerdict, VehicleClock


@pytest.mark.parametrize("speed", [1.0, 5.0, 10.0])
def test_rate_recovered_from_jittery_stamps(speed: float) -> None:
    rng = np.random.default_rng(3)
    clock = VehicleClock(window=3.0)
    for k in range(400):
        local = 100.0 + 0.01 * k + rng.uniform(0.0, 0.002)  # receive jitter up to 2 ms
        clock.add(local, 7.0 + speed * 0.01 * k)
    assert clock.rate == pytest.approx(speed, rel=0.02)
    # Mapping to vehicle time and back is consistent, and extrapolation follows the rate.
    local = 104.5
    assert clock.local_time(clock.vehicle_time(local)) == pytest.approx(local)
    assert clock.vehicle_time(local + 1.0) - clock.vehicle_time(local) == pytest.approx(clock.rate)


def test_slightly_older_stamp_is_ignored_and_reboot_restarts() -> None:
    clock = VehicleClock()
    assert clock.add(0.0, 10.0)
    assert not clock.add(0.01, 9.99)  # reordered datagram
    assert clock.latest.vehicle == 10.0
    # far behind: a reboot candidate, confirmed by the stamps that follow it on the new timeline
    assert clock.observe(0.02, 0.5) is ClockVerdict.CANDIDATE
    for k in range(1, clock.reboot_confirm):
        assert clock.observe(0.02 + 0.01 * k, 0.5 + 0.01 * k) is ClockVerdict.CANDIDATE
    assert clock.observe(0.02 + 0.01 * clock.reboot_confirm, 0.5 + 0.01 * clock.reboot_confirm) \
        is ClockVerdict.REBOOT
    assert clock.resets == 1 and clock.reboots == 1
    assert clock.latest.vehicle == pytest.approx(0.5 + 0.01 * clock.reboot_confirm)


def test_no_stamp_yet_is_an_error() -> None:
    with pytest.raises(RuntimeError):
        VehicleClock().vehicle_time(0.0)


def test_queueing_delays_do_not_bias_the_rate() -> None:
    """A busy receiver reads stamps late, in bursts; the fit follows the least-delayed ones."""
    rng = np.random.default_rng(7)
    clock = VehicleClock(window=3.0)
    speed = 5.0
    for k in range(600):
        true_local = 0.005 * k
        # Delays: mostly 0-20 ms, growing backlog bursts up to 150 ms, never negative.
        delay = rng.exponential(0.01) + (0.15 * ((k % 100) / 100.0) if (k // 100) % 2 else 0.0)
        clock.add(true_local + delay, speed * true_local)
    assert clock.rate == pytest.approx(speed, rel=0.02)
    # Mapped time is within the smallest delays of the truth, not behind by the backlog.
    assert clock.vehicle_time(3.0) == pytest.approx(speed * 3.0, abs=speed * 0.02)


def test_mapped_time_never_leads_the_newest_stamp_by_more_than_max_lead() -> None:
    clock = VehicleClock(window=1.0, max_lead=0.05)
    for k in range(200):  # a clock whose rate halves half-way: the fit lags the change
        v = 0.01 * k if k < 100 else 1.0 + 0.005 * (k - 100)
        clock.add(0.01 * k, v)
    last = clock.latest
    assert clock.vehicle_time(last.local) <= last.vehicle + 0.05 + 1e-12
    assert clock.local_time(clock.vehicle_time(last.local + 0.2)) == pytest.approx(last.local + 0.2)


def test_a_restart_after_a_silence_is_a_reboot_even_when_the_clock_is_close() -> None:
    """The vehicle ran 3.5 s, was silent 3 s, and came back at 1.6 s: a reboot, not a reorder."""
    clock = VehicleClock()
    for k in range(350):
        clock.add(0.01 * k, 0.01 * k)
    assert clock.reboots == 0
    for k in range(clock.reboot_confirm + 1):
        clock.add(6.5 + 0.01 * k, 1.6 + 0.01 * k)
    assert clock.reboots == 1 and clock.latest.vehicle == pytest.approx(1.6 + 0.01 * clock.reboot_confirm)
    # Silence with the clock still going forward (a link outage): the fit restarts, no reboot.
    clock.add(9.0, 4.2)
    assert clock.reboots == 1 and clock.resets == 2 and not clock.fitted



def flying_clock() -> VehicleClock:
    clock = VehicleClock()
    for k in range(300):  # 3 s of ATTITUDE at 100 Hz, real time
        clock.add(0.01 * k, 100.0 + 0.01 * k)
    assert clock.fitted
    return clock


@pytest.mark.reliability
def test_one_stamp_an_hour_ahead_is_rejected_and_counted() -> None:
    clock = flying_clock()
    assert clock.observe(3.0, 100.0 + 3600.0) is ClockVerdict.FUTURE
    assert clock.rejected_future == 1
    assert clock.observe(3.01, 103.01) is ClockVerdict.ACCEPTED  # the vehicle's next stamp
    assert clock.reboots == 0 and clock.resets == 0


@pytest.mark.reliability
def test_stamps_two_seconds_ahead_every_1_5_s_move_nothing() -> None:
    clock = flying_clock()
    for k in range(300, 1800):  # 15 s, with a spoof 1.9 s ahead every 1.5 s
        local = 0.01 * k
        if k % 150 == 0:
            assert clock.observe(local, 100.0 + local + 1.9) is ClockVerdict.FUTURE
        assert clock.observe(local, 100.0 + local) is ClockVerdict.ACCEPTED
    assert clock.rejected_future == 10 and clock.reboots == 0 and clock.resets == 0


@pytest.mark.reliability
def test_a_spoofed_stamp_near_zero_is_refuted_by_the_running_clock() -> None:
    clock = flying_clock()
    assert clock.observe(3.0, 0.2) is ClockVerdict.CANDIDATE  # looks like a restart...
    assert clock.observe(3.01, 103.01) is ClockVerdict.ACCEPTED  # ...but the vehicle goes on
    assert clock.reboots_refuted == 1 and clock.reboots == 0


@pytest.mark.reliability
def test_random_stamps_from_fuzz_never_make_a_reboot() -> None:
    rng = np.random.default_rng(11)
    clock = flying_clock()
    for k in range(300, 6300):  # 60 s with a fuzzed stamp between every two real ones
        local = 0.01 * k
        clock.observe(local, float(rng.uniform(0.0, 4e6)))
        clock.observe(local + 0.001, 100.0 + local)
    assert clock.reboots == 0
    assert clock.vehicle_time(63.0) == pytest.approx(163.0, abs=0.05)
