"""The autopilot core: pure (no I/O, no clock, no threads); see ``docs/architecture.md``.

One :class:`Autopilot` per vehicle composes the estimator, the mission, the hybrid law, the output
model and the mode state machine; the service, the offline study, the Monte Carlo and the demo's
offline reference all fly it.
"""
