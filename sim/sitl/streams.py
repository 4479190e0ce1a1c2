"""The SITL vehicle's state messages, written once: the SITL sends them, and the offline runner's
measurement schedule (``sim.schedule``) packs the same messages to predict what the service
receives. Frames: ``eta`` NED ``[x, y, psi]`` (m, m, rad), ``nu`` body FRD ``[u, v, r]``
(m/s, m/s, rad/s), ``depth`` the NED z (m, positive down).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

if TYPE_CHECKING:
    from numpy.typing import NDArray

STATE_MESSAGES = ("ATTITUDE", "LOCAL_POSITION_NED", "ODOMETRY")
"""The messages :func:`state_message` builds (the ones the service turns into measurements)."""


def state_message(mav: mavlink.MAVLink, name: str, time_boot_ms: int, time_usec: int,
                  eta: Sequence[float] | NDArray[Any], nu: Sequence[float] | NDArray[Any], depth: float,
                  variance: Sequence[float] | None) -> mavlink.MAVLink_message:
    """One of ``STATE_MESSAGES`` for the (measured) state, stamped on the vehicle's clock.

    ``variance``: the sensors' variances ``[x, y, psi, u, v, r]`` for ODOMETRY's covariances, or
    None when unknown (the covariance's first element is then NaN, as MAVLink specifies)."""
    psi = float(eta[2])
    c, s = math.cos(psi), math.sin(psi)
    if name == "ATTITUDE":
        return mav.attitude_encode(time_boot_ms, 0.0, 0.0, psi, 0.0, 0.0, float(nu[2]))
    if name == "LOCAL_POSITION_NED":
        vn, ve = c * nu[0] - s * nu[1], s * nu[0] + c * nu[1]
        return mav.local_position_ned_encode(time_boot_ms, float(eta[0]), float(eta[1]), depth,
                                             float(vn), float(ve), 0.0)
    if name == "ODOMETRY":
        q = [math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)]
        if variance is None:
            pose_cov = [math.nan] + [0.0] * 20
            vel_cov = [math.nan] + [0.0] * 20
        else:
            pose_cov = [0.0] * 21
            vel_cov = [0.0] * 21
            pose_cov[0], pose_cov[6], pose_cov[20] = variance[0], variance[1], variance[2]
            vel_cov[0], vel_cov[6], vel_cov[20] = variance[3], variance[4], variance[5]
        return mav.odometry_encode(
            time_usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
            float(eta[0]), float(eta[1]), depth, q, float(nu[0]), float(nu[1]), 0.0,
            0.0, 0.0, float(nu[2]), pose_cov, vel_cov, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)
    raise ValueError(f"not a state message: {name!r} (expected one of {', '.join(STATE_MESSAGES)})")
