"""Reference paths: the paper's straight line and circle, waypoint paths, relative missions, YAML."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.config import ConfigError
from autopilot.guidance import (
    Circle,
    StraightLine,
    WaypointPath,
    available_paths,
    load_path,
    paper_circle,
    paper_straight,
    path_from_config,
)


def samples(path, t):
    refs = [path.sample(float(x)) for x in t]
    return (np.array([r.eta for r in refs]), np.array([r.eta_dot for r in refs]),
            np.array([r.eta_ddot for r in refs]))


def assert_consistent(path, t, atol_v=1e-6, atol_a=1e-6):
    """eta_dot is the derivative of eta and eta_ddot that of eta_dot (central differences)."""
    h = 1e-4
    for x in t:
        lo, mid, hi = path.sample(x - h), path.sample(x), path.sample(x + h)
        np.testing.assert_allclose((hi.eta - lo.eta) / (2 * h), mid.eta_dot, atol=atol_v)
        np.testing.assert_allclose((hi.eta_dot - lo.eta_dot) / (2 * h), mid.eta_ddot, atol=atol_a)


def test_paper_paths_are_the_papers_formulas():
    s, c = paper_straight(), paper_circle()
    for t in (0.0, 1.5, 10.0, 60.0):
        np.testing.assert_allclose(s.sample(t).eta, [3 + 0.4 * t, 0.4 * t, math.radians(45)], atol=1e-14)
        circle_eta = [5 * math.cos(0.1 * t), 7 + 5 * math.sin(0.1 * t), 0.1 * t]
        np.testing.assert_allclose(c.sample(t).eta, circle_eta, atol=1e-14)
        # docs/control-law.md, Reference: u_r = 0, v_r = 0.5, r_r = 0.1 on the circle;
        # straight: 0.4 sqrt 2 ahead.
        np.testing.assert_allclose(c.sample(t).body_velocity, [0.0, 0.5, 0.1], atol=1e-14)
        np.testing.assert_allclose(c.sample(t).body_acceleration, 0.0, atol=1e-14)
        np.testing.assert_allclose(s.sample(t).body_velocity, [0.4 * math.sqrt(2), 0.0, 0.0], atol=1e-14)
    assert s.duration == c.duration == math.inf
    assert_consistent(s, [0.0, 7.0])
    assert_consistent(c, [0.0, 7.0, 33.0])


def test_bundled_yaml_paths_equal_the_paper_paths():
    assert {"paper_straight", "paper_circle", "waypoints"} <= set(available_paths())
    for name, path in (("paper_straight", paper_straight()), ("paper_circle", paper_circle())):
        loaded = load_path(name)
        for t in (0.0, 12.3):
            np.testing.assert_allclose(loaded.sample(t).eta, path.sample(t).eta, atol=1e-14)
            np.testing.assert_allclose(loaded.sample(t).eta_dot, path.sample(t).eta_dot, atol=1e-14)


BOX = [(0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0)]


@pytest.mark.parametrize("heading", ["path", "fixed"])
def test_waypoint_path_is_smooth_bounded_and_consistent(heading):
    path = WaypointPath(BOX, speed=0.5, accel=0.2, heading=heading, fixed_heading=0.3)
    dt = 0.01
    t = np.arange(-1.0, path.duration + 1.0, dt)
    eta, vel, acc = samples(path, t)
    # starts and ends at rest on the first and last waypoint
    np.testing.assert_allclose(eta[0, :2], BOX[0], atol=1e-12)
    np.testing.assert_allclose(eta[-1, :2], BOX[-1], atol=1e-12)
    np.testing.assert_allclose(path.sample(path.duration).eta[:2], BOX[-1], atol=1e-12)
    assert np.all(vel[[0, -1]] == 0.0) and np.all(acc[[0, -1]] == 0.0)
    # limits
    assert np.hypot(vel[:, 0], vel[:, 1]).max() <= 0.5 + 1e-12
    assert np.hypot(acc[:, 0], acc[:, 1]).max() <= 0.2 + 1e-12
    # continuity: no jump bigger than what the next derivative allows over one step
    assert np.abs(np.diff(eta[:, :2], axis=0)).max() <= 0.5 * dt + 1e-12
    assert np.abs(np.diff(vel[:, :2], axis=0)).max() <= 0.2 * dt + 1e-12
    assert np.abs(np.diff(acc[:, :2], axis=0)).max() <= 0.2 * 4 * dt  # jerk is bounded too
    assert np.abs(np.diff(eta[:, 2])).max() < 0.01
    assert np.abs(np.diff(vel[:, 2])).max() < 0.01
    assert_consistent(path, np.linspace(0.5, path.duration - 0.5, 37), atol_v=1e-6, atol_a=1e-5)
    moving = np.hypot(vel[:, 0], vel[:, 1]) > 1e-3
    if heading == "path":  # faces along the course
        course = np.arctan2(vel[moving, 1], vel[moving, 0])
        np.testing.assert_allclose(np.cos(eta[moving, 2] - course), 1.0, atol=1e-9)
        assert eta[-1, 2] == pytest.approx(math.pi)  # last leg heads south
    else:
        assert np.all(eta[:, 2] == 0.3) and np.all(vel[:, 2] == 0.0)


def test_waypoint_path_runs_on_the_legs_and_cuts_corners_a_little():
    path = WaypointPath(BOX, speed=0.5, accel=0.2)
    eta, _, _ = samples(path, np.arange(0.0, path.duration, 0.05))
    corner = np.hypot(eta[:, 0] - 10.0, eta[:, 1] - 0.0).min()
    assert 0.0 < corner < 0.5 * path.blend_time * 0.5  # near the waypoint, inside the blend
    on_first_leg = (eta[:, 0] > 3.0) & (eta[:, 0] < 7.0) & (eta[:, 1] < 1.0)
    np.testing.assert_allclose(eta[on_first_leg, 1], 0.0, atol=1e-12)


def test_short_legs_are_flown_slower_and_bad_waypoints_are_rejected():
    path = WaypointPath([(0, 0), (0.5, 0), (0.5, 0.5)], speed=1.0, accel=0.5)
    t = np.arange(0.0, path.duration, 0.01)
    _, vel, acc = samples(path, t)
    assert np.hypot(acc[:, 0], acc[:, 1]).max() <= 0.5 + 1e-12
    assert np.hypot(vel[:, 0], vel[:, 1]).max() < 1.0
    with pytest.raises(ValueError, match="coincide"):
        WaypointPath([(0, 0), (0, 0), (1, 1)], 0.5, 0.2)
    with pytest.raises(ValueError, match="too sharp"):
        WaypointPath([(0, 0), (5, 0), (0, 0.1)], 0.5, 0.2)
    WaypointPath([(0, 0), (5, 0), (0, 0.1)], 0.5, 0.2, heading="fixed")  # a reversal is fine facing one way
    with pytest.raises(ValueError, match="at least 2"):
        WaypointPath([(0, 0)], 0.5, 0.2)
    with pytest.raises(ValueError, match="heading"):
        WaypointPath(BOX, 0.5, 0.2, heading="north")


@settings(max_examples=25, deadline=None)
@given(points=st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=5),
       speed=st.floats(0.1, 2.0), accel=st.floats(0.05, 1.0))
def test_any_waypoint_path_respects_its_limits(points, speed, accel):
    try:
        path = WaypointPath(points, speed, accel, heading="fixed")
    except ValueError:
        return  # coincident waypoints
    t = np.linspace(0.0, path.duration, 400)
    eta, vel, acc = samples(path, t)
    assert np.all(np.isfinite(eta))
    assert np.hypot(vel[:, 0], vel[:, 1]).max() <= speed * (1 + 1e-9)
    assert np.hypot(acc[:, 0], acc[:, 1]).max() <= accel * (1 + 1e-9)
    np.testing.assert_allclose(eta[-1, :2], points[-1], atol=1e-9)


def test_relative_path_is_the_path_seen_from_the_engage_pose():
    base = paper_straight()
    eta0 = np.array([1.0, 2.0, math.pi / 2])
    rel = base.relative_to(eta0)
    # x_base = 3 ahead -> 3 m along the vehicle's heading (east)
    np.testing.assert_allclose(rel.sample(0.0).eta, [1.0, 5.0, math.pi / 2 + math.pi / 4], atol=1e-12)
    for t in (0.0, 5.0):
        # the body-frame reference velocity does not depend on where the mission starts
        np.testing.assert_allclose(rel.sample(t).body_velocity, base.sample(t).body_velocity, atol=1e-12)
    assert_consistent(paper_circle().relative_to([3.0, -1.0, 0.7]), [0.0, 4.0])
    same = paper_circle().relative_to([0.0, 0.0, 0.0])
    np.testing.assert_allclose(same.sample(3.0).eta, paper_circle().sample(3.0).eta, atol=1e-14)
    assert rel.duration == math.inf
    box = WaypointPath(BOX, 0.5, 0.2).relative_to([5.0, 5.0, 0.0])
    np.testing.assert_allclose(box.sample(box.duration).eta[:2], [5.0, 11.0], atol=1e-12)
    with pytest.raises(ValueError, match="eta0"):
        base.relative_to([0.0, math.nan, 0.0])


def test_path_config_is_validated_with_file_and_key():
    with pytest.raises(ConfigError, match=r"^p.yaml: radius: expected a number > 0"):
        path_from_config({"type": "circle", "center": [0, 0], "radius": -1, "omega": 0.1}, "p.yaml")
    with pytest.raises(ConfigError, match=r"^p.yaml: headnig_deg: unknown key"):
        path_from_config({"type": "straight", "start": [0, 0], "velocity": [1, 0], "headnig_deg": 3},
                         "p.yaml")
    with pytest.raises(ConfigError, match=r"^p.yaml: type: expected one of straight, circle, waypoints"):
        path_from_config({"type": "spiral"}, "p.yaml")
    with pytest.raises(ConfigError, match=r"waypoints\[1\]: expected \[north, east\]"):
        path_from_config({"type": "waypoints", "waypoints": [[0, 0], [1]], "speed": 1, "accel": 1}, "p.yaml")
    with pytest.raises(ConfigError, match="too sharp"):
        path_from_config({"type": "waypoints", "waypoints": [[0, 0], [5, 0], [0, 0]], "speed": 1,
                          "accel": 1}, "p.yaml")
    with pytest.raises(ConfigError, match=r"bundled paths: .*paper_circle"):
        load_path("no_such_path")
    fixed = path_from_config({"type": "waypoints", "waypoints": [[0, 0], [4, 3]], "speed": 1, "accel": 1,
                              "heading": "fixed", "heading_deg": 90}, "p.yaml")
    assert fixed.sample(1.0).eta[2] == pytest.approx(math.pi / 2)
    sideways = path_from_config({"type": "waypoints", "waypoints": [[0, 0], [4, 0]], "speed": 1, "accel": 1,
                                 "heading_offset_deg": 90}, "p.yaml")
    assert sideways.sample(1.0).eta[2] == pytest.approx(math.pi / 2)
    # facing east while moving north: the vehicle moves to port (negative sway, body FRD)
    assert sideways.sample(1.0).body_velocity[1] < 0 and abs(sideways.sample(1.0).body_velocity[0]) < 1e-12
    example = load_path("waypoints")
    assert isinstance(example, WaypointPath) and math.isfinite(example.duration)


def test_bad_constructor_arguments_are_rejected():
    with pytest.raises(ValueError, match="start"):
        StraightLine((0.0,), (1.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="radius"):
        Circle((0.0, 0.0), 0.0, 0.1, 0.1)
    with pytest.raises(ValueError, match="omega"):
        Circle((0.0, 0.0), 1.0, math.inf, 0.1)
