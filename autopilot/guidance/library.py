"""Reference paths from YAML (``config/paths/*.yaml``), every key validated.

One mapping per file, chosen by ``type``; angles in the file are in degrees (``*_deg``), rates
in rad/s, lengths in m, all NED:

    type: straight     start: [n, e]  velocity: [v_n, v_e]  heading_deg
    type: circle       center: [n, e]  radius  omega  heading_rate  phase_deg  heading_deg
    type: waypoints    waypoints: [[n, e], ...]  speed  accel  heading: path|fixed
                       heading_deg (fixed)  heading_offset_deg (path)

An optional ``description`` (text) is allowed in every file.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from autopilot.config import ConfigError, Section, config_file, config_names, load_yaml
from autopilot.guidance.paths import Circle, ReferencePath, StraightLine
from autopilot.guidance.waypoints import HEADING_MODES, WaypointPath

PATH_TYPES = ("straight", "circle", "waypoints")


def _straight(sec: Section) -> ReferencePath:
    return StraightLine(sec.take_vector("start", length=2), sec.take_vector("velocity", length=2),
                        math.radians(sec.take_float("heading_deg", 0.0)))


def _circle(sec: Section) -> ReferencePath:
    return Circle(sec.take_vector("center", length=2), sec.take_float("radius", positive=True),
                  sec.take_float("omega"), sec.take_float("heading_rate", 0.0),
                  phase=math.radians(sec.take_float("phase_deg", 0.0)),
                  heading=math.radians(sec.take_float("heading_deg", 0.0)))


def _waypoints(sec: Section) -> ReferencePath:
    raw = sec.take_list("waypoints")
    points = []
    for i, p in enumerate(raw):
        if (not isinstance(p, (list, tuple)) or len(p) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)):
            raise sec.error(f"waypoints[{i}]", f"expected [north, east] in m, got {p!r}")
        points.append((float(p[0]), float(p[1])))
    if len(points) < 2:
        raise sec.error("waypoints", "expected at least 2 waypoints")
    speed = sec.take_float("speed", positive=True)
    accel = sec.take_float("accel", positive=True)
    heading = sec.take_str("heading", "path", choices=HEADING_MODES)
    fixed = math.radians(sec.take_float("heading_deg", 0.0)) if heading == "fixed" else 0.0
    offset = math.radians(sec.take_float("heading_offset_deg", 0.0)) if heading == "path" else 0.0
    try:
        return WaypointPath(points, speed, accel, heading, fixed_heading=fixed, heading_offset=offset)
    except ValueError as exc:
        raise sec.error("waypoints", str(exc)) from exc


_BUILDERS = {"straight": _straight, "circle": _circle, "waypoints": _waypoints}


def path_from_config(mapping: Mapping[str, Any], source: str = "<path>") -> ReferencePath:
    """Build a path from a mapping as in config/paths/*.yaml; bad keys raise ConfigError."""
    sec = Section(mapping, source)
    kind = sec.take_str("type", choices=PATH_TYPES)
    description = sec.take_raw("description", "")
    if not isinstance(description, str):
        raise sec.error("description", f"expected text, got {description!r}")
    try:
        path = _BUILDERS[kind](sec)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(source, "<path>", str(exc)) from exc
    sec.done()
    return path


def available_paths() -> list[str]:
    """Names of the bundled paths (``config/paths/<name>.yaml``)."""
    return config_names("paths")


def load_path(name_or_path: str) -> ReferencePath:
    """A bundled path by name (``paper_straight``, ``paper_circle``, ``waypoints``) or a YAML file."""
    p = Path(name_or_path)
    if p.suffix not in (".yaml", ".yml"):
        p = config_file("paths", f"{name_or_path}.yaml")
    if not p.exists():
        raise ConfigError(str(p), "<file>", f"no such path; bundled paths: {', '.join(available_paths())}")
    return path_from_config(load_yaml(p), str(p))
