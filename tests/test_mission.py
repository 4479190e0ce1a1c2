"""Missions: the reference flown from the engage time, absolute or relative to the engage pose (NED),
holding the last point of a finite path (autopilot/mission.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.core.mission import Mission
from autopilot.guidance import load_path
from autopilot.guidance.paths import Circle, StraightLine
from autopilot.guidance.waypoints import WaypointPath


def paper_circle() -> Circle:
    return load_path("paper_circle")  # type: ignore[return-value]


def test_absolute_circle_is_the_paper_circle_in_mission_time() -> None:
    """Paper §4.2: x = 5 cos 0.1 t, y = 7 + 5 sin 0.1 t, psi = 0.1 t, with t from engage."""
    mission = Mission(paper_circle(), "absolute")
    mission.engage([0.0, 0.0, 0.0], t=12.5)
    for tm in (0.0, 3.0, 17.0, 40.0):
        ref = mission.reference(12.5 + tm)
        np.testing.assert_allclose(ref.eta[:2], [5 * math.cos(0.1 * tm), 7 + 5 * math.sin(0.1 * tm)],
                                   atol=1e-9)
        assert math.isclose(math.remainder(ref.eta[2] - 0.1 * tm, 2 * math.pi), 0.0, abs_tol=1e-9)
        # V_r of the paper: sideways at 0.5 m/s, turning at 0.1 rad/s (body FRD)
        np.testing.assert_allclose(ref.body_velocity, [0.0, 0.5, 0.1], atol=1e-9)


def test_absolute_frame_ignores_the_engage_pose() -> None:
    a, b = Mission(paper_circle()), Mission(paper_circle())
    a.engage([0.0, 0.0, 0.0], 0.0)
    b.engage([30.0, -4.0, 2.0], 0.0)
    np.testing.assert_allclose(a.reference(5.0).eta, b.reference(5.0).eta)


def test_relative_frame_places_the_path_at_the_engage_pose() -> None:
    """Relative: p = p0 + R(psi0) p_path, psi = psi0 + psi_path (NED)."""
    line = StraightLine((0.0, 0.0), (0.4, 0.0), 0.0)
    mission = Mission(line, "relative")
    eta0 = np.array([10.0, -2.0, math.pi / 2])
    mission.engage(eta0, t=100.0)
    np.testing.assert_allclose(mission.reference(100.0).eta, eta0, atol=1e-12)
    ref = mission.reference(110.0)  # 4 m "ahead" of a vehicle facing east: east by 4 m
    np.testing.assert_allclose(ref.eta, [10.0, 2.0, math.pi / 2], atol=1e-9)
    np.testing.assert_allclose(ref.eta_dot, [0.0, 0.4, 0.0], atol=1e-12)


def test_before_engage_time_is_mission_time_zero() -> None:
    mission = Mission(paper_circle())
    mission.engage([0.0, 0.0, 0.0], t=10.0)
    assert mission.mission_time(9.0) == 0.0
    np.testing.assert_allclose(mission.reference(9.0).eta, mission.reference(10.0).eta)


def test_finite_path_holds_its_last_point_with_zero_rates() -> None:
    box = WaypointPath([(0, 0), (4, 0), (4, 3)], speed=0.5, accel=0.5)
    mission = Mission(box)
    mission.engage([0.0, 0.0, 0.0], t=0.0)
    end = box.sample(box.duration)
    assert not mission.finished(box.duration - 0.1)
    for t in (box.duration, box.duration + 1.0, box.duration + 1e4):
        ref = mission.reference(t)
        assert mission.finished(t)
        np.testing.assert_allclose(ref.eta, end.eta)
        np.testing.assert_allclose(ref.eta_dot, 0.0)
        np.testing.assert_allclose(ref.eta_ddot, 0.0)
    np.testing.assert_allclose(end.eta[:2], [4.0, 3.0], atol=1e-9)


def test_progress_of_a_finite_path_runs_from_0_to_1_and_stays() -> None:
    box = WaypointPath([(0, 0), (6, 0)], speed=0.5, accel=0.5)
    mission = Mission(box)
    mission.engage([0.0, 0.0, 0.0], t=2.0)
    assert mission.progress(2.0) == 0.0
    assert 0.45 < mission.progress(2.0 + box.duration / 2) < 0.55
    assert mission.progress(2.0 + box.duration) == 1.0
    assert mission.progress(2.0 + 10 * box.duration) == 1.0


def test_progress_of_an_endless_path_stays_in_0_1() -> None:
    mission = Mission(paper_circle())
    mission.engage([0.0, 0.0, 0.0], 0.0)
    values = [mission.progress(t) for t in np.linspace(0.0, 500.0, 97)]
    assert all(0.0 <= v < 1.0 and math.isfinite(v) for v in values)


def test_re_engaging_restarts_the_clock() -> None:
    mission = Mission(paper_circle())
    mission.engage([0.0, 0.0, 0.0], 0.0)
    mission.engage([0.0, 0.0, 0.0], 50.0)
    np.testing.assert_allclose(mission.reference(50.0).eta, paper_circle().sample(0.0).eta)


def test_unknown_frame_and_unengaged_use_are_errors() -> None:
    with pytest.raises(ValueError, match="frame"):
        Mission(paper_circle(), "body")
    mission = Mission(paper_circle())
    assert not mission.engaged
    with pytest.raises(RuntimeError, match="not engaged"):
        mission.reference(0.0)
    with pytest.raises(RuntimeError, match="not engaged"):
        mission.mission_time(0.0)


@pytest.mark.parametrize("name", ["paper_straight", "paper_circle", "waypoints"])
def test_bundled_missions_give_finite_references(name: str) -> None:
    mission = Mission(load_path(name), "relative")
    mission.engage([1.0, 2.0, 0.3], 0.0)
    for t in np.linspace(0.0, 200.0, 41):
        ref = mission.reference(float(t))
        assert np.all(np.isfinite(ref.eta)) and np.all(np.isfinite(ref.eta_dot))
        assert np.all(np.isfinite(ref.eta_ddot))
