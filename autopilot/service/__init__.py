"""The companion service: a thin asyncio shell around the autopilot core (``autopilot.core``).

- ``app``: :class:`CompanionService`, the MAVLink session, scheduler and reporting around one
  :class:`autopilot.core.Autopilot`;
- ``config``: ``config/service.yaml`` validated into typed objects;
- ``vehicle_clock``, ``waker``: the vehicle's clock mapped to local time, precise wake-ups;
- ``cycle_log``: the per-cycle CSV recorder;
- ``cli``: the ``run`` subcommand.
"""

from autopilot.service.app import CompanionService

__all__ = ["CompanionService"]
