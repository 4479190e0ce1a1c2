"""The SITL vehicle: a simulated ArduSub vehicle, a separate process speaking MAVLink 2 over UDP.

- :mod:`sim.plant` (physics), :mod:`sim.sitl.vehicle` (the protocol state machine, no sockets),
  :mod:`sim.sitl.params` (its parameters), :mod:`sim.sitl.server` (the UDP loop on the simulated
  clock), :mod:`sim.sitl.truth` (ground truth out of band), :mod:`sim.sitl.cli` (``sim``).

``build_mixer(layout)`` is the vehicle's motor mixer: ArduSub's AP_Motors6DOF
(:class:`autopilot.allocation.ArduSubMixer`) for the ``vectored`` and ``vectored_6dof`` frames.
A layout with no ArduSub frame (the paper's UUV) gets a *custom* frame (FRAME_CONFIG 7): the
minimum-norm thrust distribution ``pinv(B) [forward, lateral, yaw]`` scaled so that no motor
output exceeds 1 at full stick on one axis; this is our own choice, not ArduSub's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autopilot.allocation import ArduSubMixer, MixerInputs, ThrusterLayout
from autopilot.allocation.curves import pwm_from_command
from autopilot.allocation.geometry import PLANAR_AXES
from autopilot.ardusub.rc import PWM_NEUTRAL
from sim.sitl.params import FRAME_CUSTOM, FRAME_VECTORED, FRAME_VECTORED_6DOF
from sim.sitl.vehicle import MotorMixer

Array = NDArray[np.float64]

FRAME_CONFIG_OF = {"vectored": FRAME_VECTORED, "vectored_6dof": FRAME_VECTORED_6DOF, "none": FRAME_CUSTOM}


def frame_config_of(layout: ThrusterLayout) -> int:
    """ArduSub FRAME_CONFIG number of a layout's frame (1 vectored, 2 vectored_6dof, 7 custom)."""
    return FRAME_CONFIG_OF[layout.frame]


def _ordered(layout: ThrusterLayout) -> ThrusterLayout:
    order = sorted(range(len(layout.thrusters)),
                   key=lambda i: (layout.thrusters[i].motor is None, layout.thrusters[i].motor or 0, i))
    return ThrusterLayout(layout.vehicle, tuple(layout.thrusters[i] for i in order), layout.frame,
                          layout.source)


def build_mixer(layout: ThrusterLayout) -> MotorMixer:
    """(pilot [roll, pitch, yaw, throttle, forward, lateral] in [-1, 1], MOT_n_DIRECTION) -> PWM (us)."""
    n = len(layout.thrusters)
    if layout.frame in ("vectored", "vectored_6dof"):
        mixers: dict[tuple[int, ...], ArduSubMixer] = {}

        def ardusub(axes: Array, directions: Array) -> Array:
            dirs = tuple(int(d) for d in directions)
            mixer = mixers.get(dirs)
            if mixer is None:
                mixer = mixers.setdefault(dirs, ArduSubMixer(layout.frame, dirs))
            pwm = np.full(n, float(PWM_NEUTRAL))
            pwm[:mixer.n_motors] = mixer.pwm(MixerInputs.from_array(axes))
            return pwm

        return ardusub
    B = _ordered(layout).allocation_matrix(PLANAR_AXES)  # rows X, Y, N; columns motor order
    pinv = np.linalg.pinv(B)
    scale = np.abs(pinv).max(axis=0)
    per_axis = pinv / np.where(scale > 0, scale, 1.0)   # full stick on one axis: max |output| = 1

    def custom(axes: Array, directions: Array) -> Array:
        forward, lateral, yaw = axes[4], axes[5], axes[2]
        out = np.clip(per_axis @ np.array([forward, lateral, yaw]), -1.0, 1.0) * directions
        return pwm_from_command(out)[0].astype(float)

    return custom
