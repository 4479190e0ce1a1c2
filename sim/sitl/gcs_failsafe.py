"""The SITL vehicle's GCS failsafe, as ArduSub's ``Sub::failsafe_gcs_check`` (ArduSub/failsafe.cpp).

What ArduSub does, and this module imitates:

- The GCS counts as seen on every HEARTBEAT whose sysid is ``SYSID_MYGCS``
  (``GCS_MAVLINK::handle_heartbeat``, libraries/GCS_MAVLink/GCS_Common.cpp), whatever its type or
  component, and on every accepted MANUAL_CONTROL and RC_CHANNELS_OVERRIDE from that sysid
  (``gcs().sysid_myggcs_seen()`` in ArduSub/GCS_Mavlink.cpp). A companion that sends as sysid 255
  therefore keeps the failsafe from ever seeing a lost topside: the trap is kept on purpose.
- Nothing happens before a GCS has been seen ("we've never seen a GCS, so we don't failsafe"),
  or with ``FS_GCS_ENABLE`` 0.
- No GCS for ``FS_GCS_TIMEOUT`` s (default 5): the warning ``MYGCS: <id>, heartbeat lost``,
  repeated every 30 s while it lasts; the action runs once, and only while armed:
  ``FS_GCS_ENABLE`` 1 warn only, 2 disarm (ArduSub's default), 3 depth hold (ALT_HOLD), 4 surface
  (SURFACE) (``FS_GCS_*`` in ArduSub/defines.h; defaults in ArduSub/Parameters.cpp and
  ArduSub/config.h). If the mode cannot be set, ArduSub disarms; the SITL accepts both modes.
- The failsafe clears as soon as the GCS is seen again (no action on recovery).

The SITL flies every mode like MANUAL in the horizontal plane with its depth held, so the depth
hold and surface actions show as the mode in the HEARTBEAT, not as a change of depth.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from autopilot.ardusub.modes import ArduSubMode

FS_GCS_DISABLED = 0
FS_GCS_WARN_ONLY = 1
FS_GCS_DISARM = 2
FS_GCS_HOLD = 3
FS_GCS_SURFACE = 4
FS_GCS_ENABLE_DEFAULT = FS_GCS_DISARM   # ArduSub/Parameters.cpp
FS_GCS_TIMEOUT_DEFAULT = 5.0            # s, FS_GCS_TIMEOUT_S in ArduSub/config.h
WARN_INTERVAL_S = 30.0                  # the warning repeats every 30 s (failsafe.cpp)

ACTION_MODES = {FS_GCS_HOLD: int(ArduSubMode.ALT_HOLD), FS_GCS_SURFACE: int(ArduSubMode.SURFACE)}


@dataclass(frozen=True)
class GcsFailsafeOutcome:
    """What one check asks of the vehicle: a warning to send, a disarm, or a mode to set."""

    warning: str | None = None
    disarm: bool = False
    mode: int | None = None


NOTHING = GcsFailsafeOutcome()


class GcsFailsafe:
    """The state of the GCS failsafe; times are the vehicle's simulated seconds."""

    def __init__(self) -> None:
        self.last_seen: float | None = None
        self.active = False
        self.trips = 0
        self._last_warning = -math.inf

    def seen(self, t: float) -> None:
        """Traffic from the GCS sysid that counts (HEARTBEAT, MANUAL_CONTROL, RC override)."""
        self.last_seen = t

    def check(self, t: float, params: Mapping[str, float], armed: bool) -> GcsFailsafeOutcome:
        """One pass of ``failsafe_gcs_check`` at time ``t`` with the vehicle's parameters."""
        enable = int(params.get("FS_GCS_ENABLE", FS_GCS_ENABLE_DEFAULT))
        if enable == FS_GCS_DISABLED or self.last_seen is None:
            return NOTHING
        timeout = float(params.get("FS_GCS_TIMEOUT", FS_GCS_TIMEOUT_DEFAULT))
        if t - self.last_seen < timeout:
            self.active = False
            return NOTHING
        warning = None
        if t - self._last_warning > WARN_INTERVAL_S:
            self._last_warning = t
            warning = f"MYGCS: {int(params.get('SYSID_MYGCS', 255))}, heartbeat lost"
        if self.active or not armed:
            return GcsFailsafeOutcome(warning)
        self.active = True
        self.trips += 1
        if enable == FS_GCS_DISARM:
            return GcsFailsafeOutcome(warning, disarm=True)
        return GcsFailsafeOutcome(warning, mode=ACTION_MODES.get(enable))
